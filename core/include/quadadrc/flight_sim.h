/* The paper's flight experiment in silico (EQUATIONS.md §8, issue 4), one call per run:
 *
 *   reference → [every outer_loop.period_s] motion-capture pose → GPIO observers (x, y, z) →
 *   ADRC z law (12) and x–y law (23)–(25) → heading loop → stick map (θ*, φ*, r*, F →
 *   RC µs, exactly as the real sender) → link (latency, jitter, loss) →
 *   [every 1/bf.loop_hz] Betaflight-like angle-mode loop on the plant's attitude and gyro
 *   → four motor commands → rigid body (RK4 or Euler at the inner-loop step) in the wind
 *   field evaluated at the drone's position; a floor holds the drone before take-off.
 *
 * Timing on one clock of inner steps J (t = J / loop_hz); per step, in order:
 *   1. motion capture samples the true pose if a capture is due;
 *   2. on an outer tick (J a multiple of outer_loop.period_s · loop_hz): read the newest
 *      delivered frame; laws; heading loop; stick map; send on the link; observers
 *      updated (prediction only when no new frame arrived: the law then uses the held
 *      pose);
 *   3. the receiver polls the link (holds the last packet; centre sticks and minimum
 *      throttle before the first one);
 *   4. (outer tick) one log row;
 *   5. Betaflight-like step, wind at the drone, rigid-body step, floor contact.
 *
 * Heading: Betaflight's yaw stick is a body-rate command, so ψ is closed here:
 *   r* = clamp(ψ̇* + k_psi · wrap(ψ* − ψ_measured), ±outer_loop.yaw_rate_max).
 * z observer input: (cθcφ/m_ctrl) F_cmd with the measured angles and the thrust after
 * the law's saturation (qa_adrc_z's u_z_applied); x, y observers: as outer_loop's
 * observer_input and inner_lag_s say (the paper: (13) at the angle references,
 * qa_adrc_xy's u_applied). The controller's mass (z.mass_kg) is separate
 * from the plant's (body.mass_kg). Whatever the real drone does differently (motor lag,
 * thrust-map error, inner-loop lag, drag, wind, latency) is the observers' disturbance.
 *
 * Floor: when ground_enabled, the body's z never goes below ground_z_m; on contact the
 * velocity is zeroed (no bounce, no sliding; attitude and rates untouched).
 * No heap, no globals, no I/O.
 */
#ifndef QUADADRC_FLIGHT_SIM_H
#define QUADADRC_FLIGHT_SIM_H
#include "quadadrc/qa_types.h"
#include "quadadrc/gpio.h"
#include "quadadrc/control.h"
#include "quadadrc/reference.h"
#include "quadadrc/sim.h"
#include "quadadrc/rigid_body.h"
#include "quadadrc/stick_map.h"
#include "quadadrc/betaflight_like.h"
#include "quadadrc/sensing.h"
#include "quadadrc/wind.h"

/* Logged signals (one row per outer tick; names with units from qa_flight_signal_name). */
typedef enum {
    QA_FS_T = 0,
    QA_FS_X, QA_FS_Y, QA_FS_Z, QA_FS_PSI, QA_FS_THETA, QA_FS_PHI,   /* true pose */
    QA_FS_VX, QA_FS_VY, QA_FS_VZ,                                   /* true world velocity */
    QA_FS_P, QA_FS_Q, QA_FS_R,                                      /* true body rates */
    QA_FS_X_MEAS, QA_FS_Y_MEAS, QA_FS_Z_MEAS,                       /* held mocap pose */
    QA_FS_PSI_MEAS, QA_FS_THETA_MEAS, QA_FS_PHI_MEAS,
    QA_FS_MOCAP_FRESH,                                              /* 1: a new frame this tick */
    QA_FS_X_REF, QA_FS_Y_REF, QA_FS_Z_REF,
    QA_FS_VX_REF, QA_FS_VY_REF, QA_FS_VZ_REF,
    QA_FS_AX_REF, QA_FS_AY_REF, QA_FS_AZ_REF,
    QA_FS_PSI_REF, QA_FS_THETA_REF, QA_FS_PHI_REF,
    QA_FS_YAW_RATE_CMD, QA_FS_THRUST_CMD,
    QA_FS_UX, QA_FS_UY, QA_FS_UZ,                                   /* applied (observer inputs) */
    QA_FS_X_HAT, QA_FS_Y_HAT, QA_FS_Z_HAT,
    QA_FS_VX_HAT, QA_FS_VY_HAT, QA_FS_VZ_HAT,
    QA_FS_XI_X_HAT, QA_FS_XI_Y_HAT, QA_FS_XI_Z_HAT,
    QA_FS_RC_ROLL_SENT, QA_FS_RC_PITCH_SENT, QA_FS_RC_THROTTLE_SENT, QA_FS_RC_YAW_SENT,
    QA_FS_RC_ROLL_RECV, QA_FS_RC_PITCH_RECV, QA_FS_RC_THROTTLE_RECV, QA_FS_RC_YAW_RECV,
    QA_FS_RC_AGE,                                                   /* t − send time of held packet */
    QA_FS_MOTOR0, QA_FS_MOTOR1, QA_FS_MOTOR2, QA_FS_MOTOR3,
    QA_FS_THRUST_TRUE,                                              /* k Σ ω_i² */
    QA_FS_WIND_X, QA_FS_WIND_Y, QA_FS_WIND_Z,                       /* air velocity at the drone */
    QA_FS_LINK_LOST,                                                /* this tick's packet lost */
    QA_FS_SAT_THRUST, QA_FS_SAT_ANGLE,
    QA_FS_POSE_AGE,                                                 /* t − capture time of the held pose */
    QA_FS_COUNT
} qa_flight_signal;

/* Column name with unit, e.g. "thrust_n"; NULL when out of range. */
const char *qa_flight_signal_name(int sig);

typedef struct {
    /* plant */
    qa_rigid_params body;          /* the drone (initialised by qa_flight_check/run) */
    int body_method;               /* qa_rigid_method at the inner-loop step */
    qa_real pos0_m[3];             /* start: at rest, level, rotors at idle */
    qa_real yaw0_rad;
    int ground_enabled;
    qa_real ground_z_m;            /* lowest CoM height (resting on the legs) */
    qa_wind_params wind;
    /* flight controller (the stick map in bf.sticks is also the sender's) */
    qa_bf_params bf;
    /* sensing */
    qa_mocap_params mocap;
    qa_link_params link;
    /* outer loop */
    qa_reference reference;
    qa_real duration_s;            /* an integer multiple of outer_loop.period_s */
    qa_real transient_s;           /* summary statistics use t >= transient_s */
    int log_every;                 /* one row every log_every outer ticks */
    /* the outer loop (period an integer multiple of 1/bf.loop_hz; controller mass, gains,
     * thrust limits, tilt guard, observers, heading loop, g, options) */
    qa_outer_params outer_loop;
    int observer_init_from_state;  /* 1: observers start at pos0, at rest, ξ̂z = −g */
    qa_real divergence_error_m;    /* the run ends as diverged when ‖q − q*‖ exceeds this (0: off) */
} qa_flight_config;

typedef struct {
    int status;
    int samples;                   /* logged rows */
    int steps;                     /* outer ticks executed */
    long inner_steps;
    int diverged;                  /* state non-finite, |pos| > 1e4 m, position error above
                                    * divergence_error_m, or rigid step failed */
    qa_real diverged_at_s;
    qa_real position_error_rms_m;  /* true position vs reference, t >= transient_s */
    qa_real max_position_error_m;
    qa_real max_position_error_at_s;
    qa_real yaw_error_rms_rad;
    qa_real thrust_rms_n;          /* commanded F */
    int thrust_saturated_steps;    /* outer ticks with F clamped by the z law */
    int angle_saturated_steps;
    long torque_saturated_steps;   /* inner steps whose mixer scaled the roll/pitch/yaw demand
                                    * down or whose PID sum hit pidsum_limit */
    qa_real longest_thrust_saturation_s; /* longest run of consecutive saturated ticks */
    int mocap_captured, mocap_dropped, mocap_fresh_ticks;
    int link_sent, link_lost;
} qa_flight_summary;

/* Thrust map of the stick map from the plant model ("identification" in silico):
 * throttle fraction t → motor idle + (max − idle) t (Betaflight mixer at zero
 * attitude demand) → ω = ω_min + (ω_max − ω_min) cmd → F = 4 k ω², which is exactly
 * the parametric curve F = F_max (u0 + (1 − u0) t)² of stick_map.h: sets
 * thrust_table_len = 0, thrust_gamma = 2, thrust_offset = u0, thrust_max_n = F_max.
 * Static (motor lag ignored). */
int qa_flight_thrust_map_from_plant(const qa_rigid_params *body, const qa_bf_params *bf,
                                    qa_stick_map *sticks);

/* Documented defaults (EQUATIONS.md §8 where it speaks; see flight_sim.c):
 * body, bf: qa_rigid_params_default, qa_bf_params_default, thrust map from the plant;
 * RK4 plant; start (0, 0, 0.05) m, ψ 0, floor at 0.05 m; wind params default with the
 * fan OFF; mocap and link defaults; reference: hold at the start; outer 5 ms; 50 s;
 * transient 0; controller m 0.45 kg, k1z 6, k0z 9, k1xy 3, k0xy 2.25, F in
 * [F(throttle 0), 0.8 F_max], tilt guard 0.5, angle limit 0.35 rad, u_z floor 1 m/s²;
 * observers r = 1, ζ 4, ωn 35, p = ωn (λ 42875, 11025, 315), RK4, started from the
 * state; heading k_psi 1 1/s, |r*| <= 1 rad/s. */
int qa_flight_config_default(qa_flight_config *c);
int qa_flight_check(const qa_flight_config *c);
int qa_flight_rows(const qa_flight_config *c);
/* out (may be NULL) is [QA_FS_COUNT][capacity] (signal-major); summary must not be NULL. */
int qa_flight_run(const qa_flight_config *c, qa_real *out, int capacity, qa_flight_summary *summary);

#endif
