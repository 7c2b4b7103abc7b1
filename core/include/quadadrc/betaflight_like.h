/* quadadrc core: a Betaflight-4.x-like ANGLE mode inner loop and QUADX mixer.
 *
 * It lets the outer loop be tuned in simulation against the flight controller it will
 * meet on the real drone: RC channels (us) in, four motor commands in [0, 1] out.
 *
 *   RC us --stick_map--> angle targets (roll, pitch), yaw-rate target, throttle
 *   angle error * angle_strength/10 (+ earth-ref yaw coupling, PT3 50 Hz) -> rate setpoint
 *   rate PID per axis (Betaflight PTERM/ITERM/DTERM scaling, PT1 gyro and D-term filters,
 *   I-term limit, windup attenuation, I-term relax) -> PID sums (1000 = full motor range)
 *   QUADX mixer with Betaflight's legacy desaturation, motor idle and limits -> motors
 *
 * Frames: body FLU (x forward, y left, z up), world z up, Euler ZYX (psi, theta, phi),
 * R = Rz(psi) Ry(theta) Rx(phi); gyro p, q, r about body x, y, z. Betaflight's internal
 * roll, pitch and yaw signs coincide with FLU p, q, r (roll right, nose down and
 * counter-clockwise-from-above positive; derivation in stick_map.c), so no axis is
 * negated here; the only sign flips are Betaflight's own (yaw stick, yaw PID in mixer).
 *
 * Motor order (project-wide, Betaflight QUADX): 0 rear-right (CW), 1 front-right (CCW),
 * 2 rear-left (CCW), 3 front-left (CW), spin seen from above.
 *
 * Always armed; angle mode always on; no disarm, no motor_stop, no TPA, no D-max, no
 * anti-gravity, no dynamic filters (documented simplifications). Fixed step 1/loop_hz,
 * state in the struct, no heap, no globals, no I/O. Non-finite inputs never give NaN.
 */
#ifndef QUADADRC_BETAFLIGHT_LIKE_H
#define QUADADRC_BETAFLIGHT_LIKE_H

#include "quadadrc/qa_types.h"
#include "quadadrc/stick_map.h"

/* Betaflight pid.h scaling constants */
#define QA_BF_PTERM_SCALE QA_R(0.032029)
#define QA_BF_ITERM_SCALE QA_R(0.244381)
#define QA_BF_DTERM_SCALE QA_R(0.000529)
#define QA_BF_FEEDFORWARD_SCALE QA_R(0.013754)
#define QA_BF_PID_MIXER_SCALING QA_R(1000.0)

/* flags in qa_bf_output.flags (OR-ed); stick-map flags are in qa_bf_output.stick_flags */
#define QA_BF_NONFINITE_RC    (1u << 0) /* an RC channel was NaN/inf: safe value used */
#define QA_BF_NONFINITE_MEAS  (1u << 1) /* a measurement was NaN/inf: last good value held */
#define QA_BF_MIX_SATURATED   (1u << 2) /* motor mix range > 1: roll/pitch/yaw scaled down */
#define QA_BF_PIDSUM_LIMITED  (1u << 3) /* a PID sum hit pidsum_limit */
#define QA_BF_ITERM_RESET     (1u << 4) /* throttle below min_check, no airmode: I held 0 */
#define QA_BF_STATE_RESET     (1u << 5) /* internal state went non-finite and was reset */

typedef struct {
    qa_real loop_hz;            /* PID loop rate, default 4000; 100..100000 */
    qa_stick_map sticks;        /* RC interpretation, shared with the MSP sender */
    /* rate PID gains in Betaflight units, roll, pitch, yaw (4.4 defaults) */
    qa_real pid_p[3];           /* 45, 47, 45 */
    qa_real pid_i[3];           /* 80, 84, 80 (yaw Ki x2.5 inside, as Betaflight) */
    qa_real pid_d[3];           /* 40, 46, 0 */
    qa_real pid_f_yaw;          /* yaw rate feedforward (Betaflight default 120); default 0 */
    /* angle mode */
    qa_real angle_strength;     /* PID_LEVEL P `angle_p_gain` 50 -> 5 deg/s per deg */
    qa_real angle_feedforward;  /* PID_LEVEL F (4.5+ default 50); default 0 = off */
    qa_real angle_ff_lpf_hz;    /* PT3 cutoff of the angle feedforward, default 2 Hz */
    qa_real angle_earth_ref;    /* `angle_earth_ref` percent, 4.5+ default 100; 0 off */
    qa_real attitude_lpf_hz;    /* PT3 on the angle-mode rate (ATTITUDE_CUTOFF_HZ 50); 0 off */
    /* I term */
    qa_real iterm_limit;        /* `iterm_limit` 400 */
    qa_real iterm_windup;       /* `iterm_windup` percent 85; 100 = no attenuation */
    int iterm_relax;            /* 1: roll+pitch, setpoint type (Betaflight RP); 0 off */
    qa_real iterm_relax_cutoff_hz;     /* `iterm_relax_cutoff` 15 */
    qa_real iterm_relax_threshold_dps; /* ITERM_RELAX_SETPOINT_THRESHOLD 40 */
    qa_real pidsum_limit;       /* `pidsum_limit` 500 */
    qa_real pidsum_limit_yaw;   /* `pidsum_limit_yaw` 400 */
    /* filters, PT1, 0 = off */
    qa_real gyro_lpf1_hz;       /* 250 (Betaflight: dynamic 250..500) */
    qa_real gyro_lpf2_hz;       /* 500 */
    qa_real dterm_lpf1_hz;      /* 75 (Betaflight: dynamic 75..150) */
    qa_real dterm_lpf2_hz;      /* 150 */
    qa_real rc_smoothing_hz;    /* PT3 on RC-derived setpoints and throttle; 0 off */
    /* motors */
    qa_real motor_idle;         /* `dshot_idle_value` 550 -> 0.055 */
    qa_real motor_max;          /* `motor_output_limit` 100 % -> 1.0 */
    int airmode;                /* 0 (airmode-free by default) */
} qa_bf_params;

typedef struct {
    qa_real roll_rad;           /* phi, ZYX Euler of the FLU body */
    qa_real pitch_rad;          /* theta (> 0 nose down) */
    qa_real gyro_rad_s[3];      /* p, q, r */
} qa_bf_measurement;

typedef struct {
    qa_real motor[4];               /* commands in [0, 1], motor order above */
    qa_real angle_target_deg[2];    /* roll, pitch targets after RC smoothing */
    qa_real rate_setpoint_dps[3];   /* p, q, r setpoints fed to the rate PIDs */
    qa_real pid_sum[3];             /* P+I+D+F before pidsum_limit, Betaflight units */
    qa_real iterm[3];
    qa_real throttle;               /* mixer throttle after desaturation, [0, 1] */
    qa_real motor_mix_range;        /* max - min of the roll/pitch/yaw mix (pre-scaling) */
    unsigned flags;                 /* QA_BF_* */
    unsigned stick_flags;           /* QA_STICK_* from the stick map */
} qa_bf_output;

typedef struct {
    qa_bf_params p;
    qa_real dt;
    qa_real kp[3], ki[3], kd[3], kf_yaw;
    qa_real g_gyro1, g_gyro2, g_dterm1, g_dterm2, g_att, g_relax, g_rc, g_aff;
    /* state */
    int primed;
    qa_real gyro1[3], gyro2[3], dterm1[3], dterm2[3], prev_dterm[3];
    qa_real iterm[3];
    qa_real relax_lpf[3];
    qa_real att_pt3[2][3];
    qa_real aff_pt3[2][3];
    qa_real rc_pt3[4][3];           /* roll target, pitch target, yaw rate, throttle */
    qa_real prev_angle_target[2];
    qa_real prev_yaw_sp;
    qa_real last_meas[5];           /* last finite roll, pitch, p, q, r */
    qa_real motor_mix_range;        /* previous loop's, for the windup attenuation */
} qa_bf;

void qa_bf_params_default(qa_bf_params *p);
/* validate p, copy it, derive gains and filter coefficients, reset the state */
qa_status qa_bf_init(qa_bf *bf, const qa_bf_params *p);
/* zero the I terms and filter states (next step primes the filters) */
void qa_bf_reset(qa_bf *bf);
/* the loop period 1/loop_hz (s) */
qa_real qa_bf_dt(const qa_bf *bf);
/* one PID loop: advances by qa_bf_dt(bf). Returns out->flags. */
unsigned qa_bf_step(qa_bf *bf, const qa_rc_channels *rc, const qa_bf_measurement *meas,
                    qa_bf_output *out);
/* the mixer alone: PID sums (Betaflight units, FLU signs) and throttle in [0, 1] ->
 * motors in [motor_idle, motor_max]; returns QA_BF_MIX_SATURATED / QA_BF_PIDSUM_LIMITED
 * flags; *mix_range (may be NULL) gets the pre-scaling mix range */
unsigned qa_bf_mix(const qa_bf_params *p, const qa_real pid_sum[3], qa_real throttle,
                   qa_real motor[4], qa_real *throttle_out, qa_real *mix_range);
/* ZYX Euler angles (rad) of a unit quaternion w, x, y, z (body -> world, FLU); any
 * pointer may be NULL. Non-finite or zero quaternion -> QA_ERR_NONFINITE, angles 0. */
qa_status qa_bf_euler_from_quat(const qa_real q_wxyz[4], qa_real *roll, qa_real *pitch,
                                qa_real *yaw);

#endif
