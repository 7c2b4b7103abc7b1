/* quadadrc core: outer-loop setpoints <-> RC channel microseconds, Betaflight angle mode.
 *
 * ONE module shared by the simulator (betaflight_like.c) and, via the Python binding,
 * by the real-time MSP sender, so both sides read the sticks the same way.
 *
 * Quantities on the setpoint side (the paper's, EQUATIONS.md sec. 1 and 8):
 *   roll_rad   phi*   ZYX Euler roll of the FLU body (x forward, y left, z up)
 *   pitch_rad  theta* ZYX Euler pitch; theta > 0 tilts thrust toward +x (nose down)
 *   yaw_rate   r*     body z rate (rad/s, z up, counter-clockwise seen from above);
 *                     equals psi-dot when level
 *   thrust_n   F      total thrust (N)
 *
 * Sign conventions (derived from Betaflight facts, see stick_map.c, tested):
 *   roll stick above 1500 us  -> roll right            -> phi > 0   (sign +1)
 *   pitch stick above 1500 us -> nose down, fly fwd    -> theta > 0 (sign +1)
 *   yaw stick above 1500 us   -> nose right (CW above) -> r < 0     (sign -1)
 *
 * Rounding: setpoint -> us functions return integer-valued microseconds (round half up,
 * i.e. floor(x + 0.5)), the value an MSP_SET_RAW_RC frame carries. us -> setpoint
 * functions accept fractional us. Every function is total: non-finite input gives the
 * safe value (centre stick, minimum throttle) and sets a QA_STICK_NAN_* flag; input
 * beyond the limits is clamped and sets a QA_STICK_SAT_* flag. Never NaN out.
 */
#ifndef QUADADRC_STICK_MAP_H
#define QUADADRC_STICK_MAP_H

#include "quadadrc/qa_types.h"

#define QA_STICK_TABLE_MAX 16

enum { QA_AXIS_ROLL = 0, QA_AXIS_PITCH = 1, QA_AXIS_YAW = 2 };

/* Betaflight `rates_type`, the two implemented (our own numbering, not Betaflight's
 * enum values: there BETAFLIGHT = 0 and ACTUAL = 3). */
typedef enum { QA_RATES_BETAFLIGHT = 0, QA_RATES_ACTUAL = 1 } qa_rates_type;

/* flags returned by the mapping functions (OR-ed) */
#define QA_STICK_SAT_ROLL     (1u << 0)
#define QA_STICK_SAT_PITCH    (1u << 1)
#define QA_STICK_SAT_YAW      (1u << 2)
#define QA_STICK_SAT_THROTTLE (1u << 3)
#define QA_STICK_NAN_ROLL     (1u << 4)
#define QA_STICK_NAN_PITCH    (1u << 5)
#define QA_STICK_NAN_YAW      (1u << 6)
#define QA_STICK_NAN_THROTTLE (1u << 7)

/* One axis of a Betaflight rate profile, in the CLI's integer units:
 *   BETAFLIGHT: rc_rate = roll_rc_rate (x0.01), super_rate = roll_srate (x0.01), expo x0.01
 *   ACTUAL:     rc_rate = centre sensitivity /10 deg/s, super_rate = max rate /10 deg/s */
typedef struct {
    qa_real rc_rate;
    qa_real super_rate;
    qa_real expo;
} qa_rate_curve;

typedef struct {
    /* receiver */
    qa_real us_min;          /* 1000, Betaflight PWM_RANGE_MIN */
    qa_real us_mid;          /* 1500, Betaflight rx `mid_rc` */
    qa_real us_max;          /* 2000, Betaflight PWM_RANGE_MAX */
    qa_real deadband_us;     /* roll/pitch `deadband`, default 0 */
    qa_real yaw_deadband_us; /* `yaw_deadband`, default 0 */
    qa_real min_check_us;    /* `min_check` 1050: throttle at or below reads as zero */
    /* rates */
    int rates_type;                 /* qa_rates_type; default ACTUAL */
    qa_rate_curve rates[3];         /* roll, pitch, yaw; default 67, 67, 0 (linear 670 deg/s) */
    qa_real rate_limit_dps[3];      /* `rate_limit`, default 1998 */
    /* angle mode */
    qa_real angle_limit_deg;        /* `angle_limit`: 60 in 4.5+, `level_angle_limit` 55 in 4.3/4.4 */
    int angle_from_rates;           /* 1: 4.5+ angle = limit*rate(x)/rate(1); 0: 4.3/4.4 limit*x */
    /* stick direction -> setpoint sign, +1 or -1 per axis; default {+1, +1, -1} */
    int sign[3];
    /* throttle -> thrust. thrust_table_len >= 2: measured table, strictly increasing in
     * both columns, piecewise-linear both ways (monotone, exactly invertible). 0: the
     * parametric curve F(t) = thrust_max_n * (u0 + (1 - u0) t)^gamma on Betaflight's
     * throttle fraction t = (us - min_check) / (us_max - min_check) clamped to [0, 1]. */
    int thrust_table_len;
    qa_real thrust_table_us[QA_STICK_TABLE_MAX];
    qa_real thrust_table_n[QA_STICK_TABLE_MAX];
    qa_real thrust_max_n;   /* default 25 N (3-inch, 4S; reconstruction, identify it) */
    qa_real thrust_gamma;   /* default 2 (thrust ~ omega^2, omega ~ command) */
    qa_real thrust_offset;  /* u0 in [0, 1), default 0 */
} qa_stick_map;

typedef struct {
    qa_real roll_rad;
    qa_real pitch_rad;
    qa_real yaw_rate_rad_s;
    qa_real thrust_n;
} qa_stick_setpoint;

/* RC channels in Betaflight's default AETR order (MSP_SET_RAW_RC channels 1..4). */
typedef struct {
    qa_real roll_us;
    qa_real pitch_us;
    qa_real throttle_us;
    qa_real yaw_us;
} qa_rc_channels;

void qa_stick_map_default(qa_stick_map *m);
qa_status qa_stick_map_validate(const qa_stick_map *m);
/* copy a measured (us, N) table; n in 2..QA_STICK_TABLE_MAX, strictly increasing */
qa_status qa_stick_map_set_thrust_table(qa_stick_map *m, const qa_real *us,
                                        const qa_real *thrust_n, int n);
/* parametric curve through a measured hover point: sets thrust_max_n so that
 * F(hover_us) = hover_thrust_n (e.g. m g), with the given gamma and offset u0 */
qa_status qa_stick_map_set_thrust_hover(qa_stick_map *m, qa_real hover_us,
                                        qa_real hover_thrust_n, qa_real gamma,
                                        qa_real offset);

/* Betaflight's rate curve: stick deflection x in [-1, 1] -> deg/s (sign of x kept),
 * constrained to rate_limit_dps. */
qa_real qa_stick_rate_dps(const qa_stick_map *m, int axis, qa_real deflection);
/* us -> Betaflight rcDeflection in [-1, 1] (above mid positive, deadband applied) */
qa_real qa_stick_deflection(const qa_stick_map *m, int axis, qa_real us, unsigned *flags);
/* deflection -> us (unrounded), inverse of qa_stick_deflection */
qa_real qa_stick_deflection_to_us(const qa_stick_map *m, int axis, qa_real deflection);
/* Betaflight's angle-mode target (deg, stick-above-mid positive) for a deflection */
qa_real qa_stick_angle_target_deg(const qa_stick_map *m, int axis, qa_real deflection);

/* roll/pitch (axis 0 or 1): us <-> paper angle (rad) */
qa_real qa_stick_us_to_angle(const qa_stick_map *m, int axis, qa_real us, unsigned *flags);
qa_real qa_stick_angle_to_us(const qa_stick_map *m, int axis, qa_real angle_rad,
                             unsigned *flags);
/* yaw: us <-> body yaw rate r (rad/s, z up) */
qa_real qa_stick_us_to_yaw_rate(const qa_stick_map *m, qa_real us, unsigned *flags);
qa_real qa_stick_yaw_rate_to_us(const qa_stick_map *m, qa_real rate_rad_s, unsigned *flags);
/* throttle: Betaflight's throttle fraction in [0, 1], and us <-> thrust (N) */
qa_real qa_stick_throttle_fraction(const qa_stick_map *m, qa_real us, unsigned *flags);
qa_real qa_stick_us_to_thrust(const qa_stick_map *m, qa_real us, unsigned *flags);
qa_real qa_stick_thrust_to_us(const qa_stick_map *m, qa_real thrust_n, unsigned *flags);

/* all four at once; return the OR of the flags */
unsigned qa_stick_map_to_rc(const qa_stick_map *m, const qa_stick_setpoint *sp,
                            qa_rc_channels *rc);
unsigned qa_stick_map_from_rc(const qa_stick_map *m, const qa_rc_channels *rc,
                              qa_stick_setpoint *sp);

#endif
