/* Control laws of EQUATIONS.md: direct ADRC z loop (12), indirect ADRC x–y loop (23) with
 * the angle references (24)–(25), attitude ADRC (32), the continuous-twisting baseline
 * (§5) with Levant's robust exact differentiator, and a PID (position and cascaded
 * attitude). Pure functions or small state structs; saturation reports the applied
 * input so observers are fed what the plant really gets. Never returns NaN. */
#ifndef QUADADRC_CONTROL_H
#define QUADADRC_CONTROL_H
#include "quadadrc/qa_types.h"

/* ---- z loop, eq. (12) ---- */
typedef struct {
    qa_real mass_kg;
    qa_real k0z, k1z;          /* error dynamics s² + k1z s + k0z */
    qa_real thrust_min_n;      /* saturation of F */
    qa_real thrust_max_n;
    qa_real tilt_cos_min;      /* guard: cθcφ is floored here before dividing (F singular at 0) */
} qa_adrc_z_params;

typedef struct {
    qa_real u_z;               /* auxiliary z input (m/s²), eq. (12) */
    qa_real thrust_n;          /* applied thrust after saturation */
    qa_real u_z_applied;       /* (cθcφ/m) F_applied: the input the z observer is fed */
    int saturated;             /* 1 when F was clamped */
} qa_adrc_z_out;

int qa_adrc_z_check(const qa_adrc_z_params *p);
/* ref = (z*, ż*, z̈*); z measured; z_hat2 = ẑ2 (velocity), z_hat3 = ẑ3 (disturbance). */
void qa_adrc_z(const qa_adrc_z_params *p, const qa_real ref[3], qa_real z, qa_real z_hat2,
               qa_real z_hat3, qa_real theta, qa_real phi, qa_adrc_z_out *out);
/* F = m u / (cθ cφ) with the tilt guard and saturation; shared by every position law. */
void qa_thrust_from_uz(const qa_adrc_z_params *p, qa_real u_z, qa_real theta, qa_real phi,
                       qa_adrc_z_out *out);

/* ---- x–y loop, eqs. (23)–(25) ---- */
typedef struct {
    qa_real k0[2], k1[2];      /* per axis x, y */
    qa_real angle_max_rad;     /* saturation of θ*, φ* */
    qa_real u_z_min;           /* guard: u_z floored here (the law is singular at u_z = 0) */
} qa_adrc_xy_params;

typedef struct {
    qa_real u[2];              /* auxiliary inputs (u_x, u_y), eq. (23) */
    qa_real theta_ref, phi_ref;/* eqs. (24)–(25), saturated */
    qa_real u_applied[2];      /* (13) evaluated at the applied angle references */
    int saturated;
} qa_adrc_xy_out;

int qa_adrc_xy_check(const qa_adrc_xy_params *p);
/* eq. (24)–(25): θ*, φ* from (u_x, u_y, u_z, ψ); u_z must be > 0 (callers guard it). */
void qa_angle_references(qa_real u_x, qa_real u_y, qa_real u_z, qa_real psi,
                         qa_real *theta_ref, qa_real *phi_ref);
/* eq. (13): the horizontal accelerations (u_x, u_y) produced by (θ, φ, ψ, u_z). */
void qa_xy_accel_from_angles(qa_real theta, qa_real phi, qa_real psi, qa_real u_z,
                             qa_real *u_x, qa_real *u_y);
/* Angle references with guard and saturation from desired (u_x, u_y); fills out->theta_ref,
 * phi_ref, u_applied, saturated (u copied in). Shared by ADRC, CT and PID. */
void qa_xy_angles_saturated(const qa_adrc_xy_params *p, const qa_real u[2], qa_real u_z,
                            qa_real psi, qa_adrc_xy_out *out);
/* eq. (23): ref_* = (x*, y*) and derivatives; q = measured (x, y); vel_hat, xi_hat from the
 * x and y observers; u_z the applied z input; psi the measured yaw. */
void qa_adrc_xy(const qa_adrc_xy_params *p, const qa_real ref_pos[2], const qa_real ref_vel[2],
                const qa_real ref_acc[2], const qa_real q[2], const qa_real vel_hat[2],
                const qa_real xi_hat[2], qa_real u_z, qa_real psi, qa_adrc_xy_out *out);

/* ---- attitude ADRC, eq. (32) ---- */
typedef struct {
    qa_real k0, k1;            /* per angle: s² + k1 s + k0 */
    qa_real tau_max;           /* |τ| limit (rad/s²) */
} qa_adrc_att_params;
int qa_adrc_att_check(const qa_adrc_att_params *p);
/* τ = −K1 η̂2 − K0 η1 − η̂3, saturated; err = η − η* (measured), err_rate_hat = η̂2,
 * gamma_hat = η̂3. */
qa_real qa_adrc_attitude(const qa_adrc_att_params *p, qa_real err, qa_real err_rate_hat,
                         qa_real gamma_hat);

/* ---- continuous twisting, §5 ---- */
typedef struct {
    qa_real k1, k2, k3, k4;    /* gains of v = −k1⌈σ⌋^(1/3) − k2⌈σ̇⌋^(1/2) + ν */
    qa_real nu_max;            /* anti-windup bound on |ν| */
    qa_real out_max;           /* |v| limit */
} qa_ct_params;
typedef struct { qa_real nu; } qa_ct_state;
/* default gains k1 = 7 L^(2/3), k2 = 5 L^(1/2), k3 = 2.3 L, k4 = 1.1 L */
int qa_ct_gains_from_L(qa_real L, qa_ct_params *p);
int qa_ct_check(const qa_ct_params *p);
/* v = ff − k1⌈σ⌋^(1/3) − k2⌈σ̇⌋^(1/2) + ν, then ν̇ = −k3⌈σ⌋^0 − k4⌈σ̇⌋^0 (Euler over dt) */
qa_real qa_ct_step(const qa_ct_params *p, qa_ct_state *s, qa_real sigma, qa_real sigma_dot,
                   qa_real ff, qa_real dt);

/* Levant's first-order robust exact differentiator (|f̈| ≤ L):
 * ż0 = −1.5 L^(1/2) ⌈z0 − f⌋^(1/2) + z1,  ż1 = −1.1 L ⌈z0 − f⌋^0 */
typedef struct { qa_real L; qa_real z0, z1; int started; } qa_red;
void qa_red_init(qa_red *d, qa_real L);
/* advance by dt with the new sample f; returns the derivative estimate z1 */
qa_real qa_red_step(qa_red *d, qa_real f, qa_real dt);

/* ---- PID with derivative on measurement, PT1-filtered D, clamped I and output ---- */
typedef struct {
    qa_real kp, ki, kd;
    qa_real i_limit;           /* |I term| bound (anti-windup by clamping) */
    qa_real out_limit;         /* |output| bound */
    qa_real d_cutoff_hz;       /* PT1 low-pass on the D term; <= 0 disables the filter */
} qa_pid_params;
typedef struct { qa_real integ, d_filt, prev_meas; int started; } qa_pid_state;
int qa_pid_check(const qa_pid_params *p);
/* u = kp e + ki ∫e + kd d(−meas)/dt (filtered), e = setpoint − meas. rate_meas, when
 * finite, is used as d(meas)/dt instead of differencing. */
qa_real qa_pid_step(const qa_pid_params *p, qa_pid_state *s, qa_real setpoint, qa_real meas,
                    qa_real rate_meas, qa_real dt);

/* Cascaded attitude PID: angle error → rate setpoint (P, limited) → rate PID → τ. */
typedef struct {
    qa_real kp_angle;          /* 1/s */
    qa_real rate_max;          /* rad/s */
    qa_pid_params rate;        /* rate loop, output in rad/s² */
} qa_pid_att_params;
int qa_pid_att_check(const qa_pid_att_params *p);
qa_real qa_pid_attitude(const qa_pid_att_params *p, qa_pid_state *s, qa_real angle_err,
                        qa_real rate_meas, qa_real dt);

#endif
