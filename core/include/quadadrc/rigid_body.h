/* Rigid-body quadrotor with four rotors: the plant for the paper's flight experiment
 * in silico (iFlight Green Hornet V2 class, X frame, 0.45 kg).
 *
 * Conventions (fixed across quadadrc):
 * - World frame: z up (x, y horizontal), gravity (0, 0, -QA_G).
 * - Body frame FLU: x forward, y left, z up; rotor thrust along body +z.
 * - Attitude: unit quaternion q = (w, x, y, z), body-to-world (v_world = R(q) v_body);
 *   renormalised after every step. Body rates (p, q, r) about body x, y, z.
 * - Euler angles: ZYX, eta = (psi, theta, phi) = (yaw, pitch, roll) in that order (the
 *   paper's eta), R = Rz(psi) Ry(theta) Rx(phi), so R e3 = (cψ sθ cφ + sψ sφ,
 *   sψ sθ cφ − cψ sφ, cθ cφ) as in EQUATIONS.md eqs. (1)–(3). Because the body frame is
 *   FLU, positive pitch theta is NOSE DOWN (and accelerates +x), positive roll phi is
 *   right side down (accelerates −y), positive yaw psi is counter-clockwise seen from
 *   above. Betaflight/NED angles differ in sign for pitch and yaw.
 * - Motor order (Betaflight QUADX): 0 rear-right, 1 front-right, 2 rear-left,
 *   3 front-left; spin seen from above 0 CW, 1 CCW, 2 CCW, 3 CW (Betaflight default,
 *   "props in"). Plus frame (Betaflight QUADP order): 0 rear (−x), 1 right (−y),
 *   2 left (+y), 3 front (+x); spin 0 CW, 1 CCW, 2 CCW, 3 CW.
 * - Wrench vector w = (F, tau_x, tau_y, tau_z): total thrust (N) and body torques
 *   (N m) from the rotors.
 *
 * No heap, no globals, no I/O. Every function returns a qa_status (0 = QA_OK).
 */
#ifndef QUADADRC_RIGID_BODY_H
#define QUADADRC_RIGID_BODY_H

#include "quadadrc/qa_types.h"

typedef enum {
    QA_FRAME_X = 0,     /* rotors at ±45° from the x axis (Betaflight QUADX) */
    QA_FRAME_PLUS = 1   /* rotors on the body axes (Betaflight QUADP) */
} qa_frame_type;

typedef enum {
    QA_RIGID_EULER = 0, /* explicit (forward) Euler, first order */
    QA_RIGID_RK4 = 1    /* classical Runge–Kutta 4 (the paper's ode4) */
} qa_rigid_method;

/* Spin direction seen from above (body +z toward the viewer). */
#define QA_SPIN_CCW 1   /* rotor angular velocity along body +z */
#define QA_SPIN_CW (-1) /* rotor angular velocity along body −z */

typedef struct {
    /* --- set by the caller (or qa_rigid_params_default) --- */
    qa_real mass_kg;
    qa_real inertia_kgm2[3][3];      /* body-frame inertia about the CoM, symmetric PD */
    qa_real arm_m;                   /* CoM to rotor axis distance */
    int frame;                       /* qa_frame_type */
    qa_real k_thrust;                /* f_i = k ω_i², N/(rad/s)² */
    qa_real c_yaw;                   /* yaw reaction moment c ω_i², N m/(rad/s)² */
    int spin_dir[4];                 /* QA_SPIN_CCW or QA_SPIN_CW per motor */
    qa_real motor_tau_s;             /* first-order motor lag; 0 = instantaneous */
    qa_real omega_min_rad_s;         /* rotor speed at command 0 (idle) */
    qa_real omega_max_rad_s;         /* rotor speed at command 1 */
    qa_real drag_lin[3];             /* body-axis linear drag, N/(m/s) */
    qa_real drag_quad[3];            /* body-axis quadratic drag, N/(m/s)² */
    qa_real drag_rot[3];             /* body-axis rotational damping, N m/(rad/s) */
    /* --- derived by qa_rigid_params_init (do not set) --- */
    qa_real inertia_inv[3][3];
    qa_real rotor_pos_m[4][2];       /* rotor (x, y) in body frame */
    qa_real alloc[4][4];             /* w = alloc · (ω_0², …, ω_3²) */
    qa_real alloc_inv[4][4];         /* ω² = alloc_inv · w */
    int initialized;                 /* 1 after a successful qa_rigid_params_init */
} qa_rigid_params;

typedef struct {
    qa_real pos_m[3];                /* world position */
    qa_real vel_m_s[3];              /* world velocity */
    qa_real quat[4];                 /* (w, x, y, z), body to world */
    qa_real rates_rad_s[3];          /* body rates p, q, r */
    qa_real omega_rad_s[4];          /* rotor speeds (magnitudes), motor order above */
} qa_rigid_state;

typedef struct {
    qa_real thrust_n;                /* F = Σ k ω_i² */
    qa_real torque_body_nm[3];       /* rotor torques (tau_x, tau_y, tau_z) */
    qa_real drag_force_body_n[3];    /* aerodynamic drag force, body axes */
    qa_real drag_torque_body_nm[3];  /* rotational damping torque, body axes */
    qa_real specific_force_body[3];  /* (thrust + drag)/m in body axes: accelerometer, m/s² */
    qa_real accel_world[3];          /* dv/dt including gravity, m/s² */
    qa_real ang_accel_body[3];       /* dΩ/dt, rad/s² */
} qa_rigid_outputs;

/* --- parameters --- */

/* Fill Green Hornet V2-class defaults (X frame; see rigid_body.c for the reasoning
 * behind each number, all guesses) and run qa_rigid_params_init. */
qa_status qa_rigid_params_default(qa_rigid_params *p);

/* Set the frame type and its default spin directions (see the motor order above). */
qa_status qa_rigid_params_set_frame(qa_rigid_params *p, int frame);

/* Validate the caller-set fields and compute the derived ones. Errors:
 * QA_ERR_NULL; QA_ERR_NONFINITE (any NaN/inf); QA_ERR_PARAM (mass, arm, k, c <= 0;
 * inertia not symmetric positive definite; unknown frame; spin not ±1; motor_tau < 0;
 * not 0 <= omega_min < omega_max; negative drag; singular allocation). */
qa_status qa_rigid_params_init(qa_rigid_params *p);

/* --- allocation ("mixer" in physics form) --- */

/* w = (F, tau_x, tau_y, tau_z) from rotor speeds squared (no clamping). */
qa_status qa_rigid_alloc_forward(const qa_rigid_params *p, const qa_real omega_sq[4],
                                 qa_real wrench[4]);

/* ω² from w; negative entries are clamped to 0 and *clamped (optional, may be NULL)
 * is set to the number of clamped rotors (0 when w is exactly realisable). Entries
 * above ω_max² are not clamped. Non-finite w → QA_ERR_NONFINITE, omega_sq zeroed. */
qa_status qa_rigid_alloc_inverse(const qa_rigid_params *p, const qa_real wrench[4],
                                 qa_real omega_sq[4], int *clamped);

/* Motor command in [0, 1] ↔ commanded rotor speed:
 * ω_cmd = ω_min + (ω_max − ω_min)·clamp(cmd, 0, 1), non-finite cmd → 0. */
qa_status qa_rigid_cmd_to_omega(const qa_rigid_params *p, const qa_real cmd[4],
                                qa_real omega_cmd[4]);
/* Inverse map, clamped to [0, 1]; non-finite ω → 0. */
qa_status qa_rigid_omega_to_cmd(const qa_rigid_params *p, const qa_real omega[4],
                                qa_real cmd[4]);

/* --- state --- */

/* At rest at pos (NULL = origin) with yaw psi, level, rotors at ω_min. */
qa_status qa_rigid_state_init(const qa_rigid_params *p, qa_rigid_state *s,
                              const qa_real pos_m[3], qa_real yaw_rad);
/* Like qa_rigid_state_init, but rotors at hover trim (F = m g, zero torque).
 * QA_ERR_PARAM if hover needs a rotor outside [ω_min, ω_max]. */
qa_status qa_rigid_state_hover(const qa_rigid_params *p, qa_rigid_state *s,
                               const qa_real pos_m[3], qa_real yaw_rad);

/* Ground plane at z = ground_z_m: when the body is below it (or on it and not rising), z is clamped to it
 * and the velocity zeroed (no bounce, no sliding); with level = 1 the body also comes to
 * rest level (rates zeroed, roll and pitch zeroed, yaw kept). Returns 1 on contact,
 * 0 in the air (and for a NULL state). */
int qa_rigid_ground_contact(qa_rigid_state *s, qa_real ground_z_m, int level);

/* --- dynamics --- */

/* Time derivative of the state for commanded rotor speeds omega_cmd (rad/s, clamped to
 * [ω_min, ω_max], non-finite → ω_min) and wind (world air velocity, m/s; NULL = still
 * air, non-finite components → 0). ds->quat is dq/dt (not normalised), ds->omega_rad_s
 * the motor lag dω/dt (0 when motor_tau_s = 0). */
qa_status qa_rigid_derivative(const qa_rigid_params *p, const qa_rigid_state *s,
                              const qa_real omega_cmd[4], const qa_real wind_world[3],
                              qa_rigid_state *ds);

/* Advance the state by dt with motor commands in [0, 1] (clamped, non-finite → 0) and a
 * wind held constant over the step. The rigid body uses `method`; the motor lag is
 * linear with a constant command over the step, so it is integrated exactly
 * (ω(t+s) = ω_cmd + (ω − ω_cmd) e^{−s/τ}, also inside the RK4 stages): stable for any
 * dt. Errors leave *s unchanged: QA_ERR_NULL, QA_ERR_PARAM (params not initialised,
 * zero quaternion), QA_ERR_DT (dt not finite and > 0), QA_ERR_METHOD,
 * QA_ERR_NONFINITE (state not finite), QA_ERR_DIVERGED (new state not finite). */
qa_status qa_rigid_step(const qa_rigid_params *p, qa_rigid_state *s,
                        const qa_real motor_cmd[4], const qa_real wind_world[3],
                        qa_real dt, int method);

/* Same with commanded rotor speeds (rad/s) instead of [0, 1] commands; they still go
 * through the motor lag and the [ω_min, ω_max] limits. */
qa_status qa_rigid_step_omega(const qa_rigid_params *p, qa_rigid_state *s,
                              const qa_real omega_cmd[4], const qa_real wind_world[3],
                              qa_real dt, int method);

/* Forces, torques, specific force (accelerometer) and accelerations at the current
 * state and rotor speeds. */
qa_status qa_rigid_outputs_eval(const qa_rigid_params *p, const qa_rigid_state *s,
                                const qa_real wind_world[3], qa_rigid_outputs *out);

/* --- attitude conversions (q = (w, x, y, z), eta = (psi, theta, phi)) --- */

/* Normalise in place; a zero or non-finite quaternion becomes identity and returns
 * QA_ERR_PARAM. */
qa_status qa_quat_normalize(qa_real q[4]);
/* Body-to-world rotation matrix of q (normalised internally), row-major:
 * R[3*i + j] = R_ij (flat arrays avoid C99's const 2-D array pitfall). */
qa_status qa_quat_to_rotm(const qa_real q[4], qa_real R[9]);
/* Unit quaternion (w >= 0) of a rotation matrix (row-major, as above). */
qa_status qa_rotm_to_quat(const qa_real R[9], qa_real q[4]);
/* ZYX Euler angles eta = (psi, theta, phi); theta in [−π/2, π/2]. */
qa_status qa_quat_to_eta(const qa_real q[4], qa_real eta[3]);
/* q = qz(psi) ⊗ qy(theta) ⊗ qx(phi). */
qa_status qa_eta_to_quat(const qa_real eta[3], qa_real q[4]);
/* R = Rz(psi) Ry(theta) Rx(phi), row-major. */
qa_status qa_eta_to_rotm(const qa_real eta[3], qa_real R[9]);
/* Euler rates (psi_dot, theta_dot, phi_dot) from body rates (p, q, r) at attitude eta;
 * QA_ERR_PARAM at gimbal lock (|cos theta| < 1e-6). */
qa_status qa_body_rates_to_eta_dot(const qa_real eta[3], const qa_real rates[3],
                                   qa_real eta_dot[3]);

#endif
