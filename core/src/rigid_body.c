/* Rigid-body quadrotor with first-order motors (see rigid_body.h for conventions).
 *
 * Equations implemented (world z up, body FLU):
 *   ṗ = v
 *   m v̇ = R (F e3 + f_drag) − m g e3                 Newton; R e3 as in eqs. (1)–(3)
 *   q̇ = ½ q ⊗ (0, Ω)                                 quaternion kinematics
 *   I Ω̇ = τ_rotor + τ_drag − Ω × (I Ω)               Euler's rotation equations
 *   τ ω̇_i = ω_cmd,i − ω_i                            first-order motor lag
 *   f_i = k ω_i², τz,i = −s_i c ω_i²                  rotor thrust and drag reaction
 *   f_drag = −(D_lin v_rel + D_quad ‖v_rel‖ v_rel),  v_rel = Rᵀ (v − v_wind)
 *   τ_drag = −D_rot Ω
 */
#include "quadadrc/rigid_body.h"

#define NX 13 /* pos 3, vel 3, quat 4, rates 3 */

/* ---------- small helpers ---------- */

/* Rotation matrix of a (not necessarily unit) quaternion: the standard formula with
 * 2/|q|² so that R stays orthogonal inside RK4 stages where |q| drifts slightly. */
static void quat_rotm_raw(const qa_real q[4], qa_real R[9])
{
    qa_real w = q[0], x = q[1], y = q[2], z = q[3];
    qa_real n2 = w * w + x * x + y * y + z * z;
    qa_real s = (n2 > 0) ? QA_R(2.0) / n2 : QA_R(0.0);
    R[0] = QA_R(1.0) - s * (y * y + z * z);
    R[1] = s * (x * y - w * z);
    R[2] = s * (x * z + w * y);
    R[3] = s * (x * y + w * z);
    R[4] = QA_R(1.0) - s * (x * x + z * z);
    R[5] = s * (y * z - w * x);
    R[6] = s * (x * z - w * y);
    R[7] = s * (y * z + w * x);
    R[8] = QA_R(1.0) - s * (x * x + y * y);
}

/* row-major 3x3 times vector, and its transpose */
static void mat3_vec(const qa_real *M, const qa_real v[3], qa_real out[3])
{
    int i;
    for (i = 0; i < 3; i++) out[i] = M[3 * i] * v[0] + M[3 * i + 1] * v[1] + M[3 * i + 2] * v[2];
}

static void mat3T_vec(const qa_real *M, const qa_real v[3], qa_real out[3])
{
    int i;
    for (i = 0; i < 3; i++) out[i] = M[i] * v[0] + M[3 + i] * v[1] + M[6 + i] * v[2];
}

/* the same for the 2-D matrices stored in qa_rigid_params */
static void mat33_vec(const qa_real M[3][3], const qa_real v[3], qa_real out[3])
{
    int i;
    for (i = 0; i < 3; i++) out[i] = M[i][0] * v[0] + M[i][1] * v[1] + M[i][2] * v[2];
}

static qa_real clamp_omega(const qa_rigid_params *p, qa_real w)
{
    if (!qa_isfinite(w)) return p->omega_min_rad_s;
    return qa_clamp(w, p->omega_min_rad_s, p->omega_max_rad_s);
}

/* Wind sanitised: NULL → still air, non-finite component → 0. */
static void wind_clean(const qa_real *wind, qa_real out[3])
{
    int i;
    for (i = 0; i < 3; i++)
        out[i] = (wind && qa_isfinite(wind[i])) ? wind[i] : QA_R(0.0);
}

/* Gauss–Jordan inverse of a 4x4 matrix with partial pivoting; 0 if (near) singular
 * relative to the largest entry. */
static int mat4_inverse(const qa_real A[4][4], qa_real Ainv[4][4])
{
    qa_real M[4][8];
    qa_real amax = 0;
    int i, j, c;
    for (i = 0; i < 4; i++)
        for (j = 0; j < 4; j++) {
            M[i][j] = A[i][j];
            M[i][j + 4] = (i == j) ? QA_R(1.0) : QA_R(0.0);
            if (QA_FABS(A[i][j]) > amax) amax = QA_FABS(A[i][j]);
        }
    if (!(amax > 0)) return 0;
    /* rows have very different scales (F ~ k, τz ~ c): scale each row to unit max so
     * pivoting and the singularity test are scale-free */
    for (i = 0; i < 4; i++) {
        qa_real rmax = 0;
        for (j = 0; j < 4; j++)
            if (QA_FABS(M[i][j]) > rmax) rmax = QA_FABS(M[i][j]);
        if (!(rmax > 0)) return 0;
        for (j = 0; j < 8; j++) M[i][j] /= rmax;
    }
    for (c = 0; c < 4; c++) {
        int piv = c;
        qa_real best = QA_FABS(M[c][c]);
        for (i = c + 1; i < 4; i++)
            if (QA_FABS(M[i][c]) > best) { best = QA_FABS(M[i][c]); piv = i; }
        if (!(best > QA_R(1e-6))) return 0;
        if (piv != c)
            for (j = 0; j < 8; j++) { qa_real t = M[c][j]; M[c][j] = M[piv][j]; M[piv][j] = t; }
        {
            qa_real d = M[c][c];
            for (j = 0; j < 8; j++) M[c][j] /= d;
        }
        for (i = 0; i < 4; i++) {
            if (i != c) {
                qa_real f = M[i][c];
                if (f != 0)
                    for (j = 0; j < 8; j++) M[i][j] -= f * M[c][j];
            }
        }
    }
    for (i = 0; i < 4; i++)
        for (j = 0; j < 4; j++) Ainv[i][j] = M[i][j + 4];
    return 1;
}

/* ---------- parameters ---------- */

qa_status qa_rigid_params_set_frame(qa_rigid_params *p, int frame)
{
    if (!p) return QA_ERR_NULL;
    if (frame != QA_FRAME_X && frame != QA_FRAME_PLUS) return QA_ERR_PARAM;
    p->frame = frame;
    /* Both Betaflight tables (QUADX: RR, FR, RL, FL; QUADP: R, Ri, L, F) spin
     * CW, CCW, CCW, CW: the mixers' yaw columns are −1, +1, +1, −1. */
    p->spin_dir[0] = QA_SPIN_CW;
    p->spin_dir[1] = QA_SPIN_CCW;
    p->spin_dir[2] = QA_SPIN_CCW;
    p->spin_dir[3] = QA_SPIN_CW;
    p->initialized = 0;
    return QA_OK;
}

qa_status qa_rigid_params_default(qa_rigid_params *p)
{
    int i, j;
    if (!p) return QA_ERR_NULL;
    /* All numbers are documented guesses for an iFlight Green Hornet V2-class 3-inch
     * quad (XING-1408 3600 KV, 4S 1550 mAh); identify them on the real drone. */

    /* 0.45 kg all-up (EQUATIONS.md §8 default). Budget used below: battery ≈ 0.175 kg,
     * 4 × (motor 19 g + prop 3 g) = 0.088 kg, frame + stack + camera ≈ 0.187 kg. */
    p->mass_kg = QA_R(0.45);

    /* Inertia, from the budget: motors as point masses at (±0.046, ±0.046) m give
     * 1.9e-4 (x, y) and 3.7e-4 (z); frame/electronics as a 0.12 × 0.10 × 0.03 m box
     * 1.7e-4 / 2.4e-4 / 3.8e-4; battery (75 × 35 × 35 mm box on top) 3.6e-5 / 1.0e-4 /
     * 1.0e-4, plus ≈ 7e-5 (x, y) from its 25 mm offset above the frame (parallel
     * axis about the common CoM). Sum ≈ diag(4.6e-4, 5.9e-4, 8.5e-4), rounded up for
     * wiring and the TPU mounts: diag(5e-4, 6e-4, 9e-4) kg m². Iyy > Ixx because the
     * battery and stack are longer along x. Products of inertia taken as 0. */
    for (i = 0; i < 3; i++)
        for (j = 0; j < 3; j++) p->inertia_kgm2[i][j] = QA_R(0.0);
    p->inertia_kgm2[0][0] = QA_R(5.0e-4);
    p->inertia_kgm2[1][1] = QA_R(6.0e-4);
    p->inertia_kgm2[2][2] = QA_R(9.0e-4);

    /* 3-inch X frame, ≈ 130 mm motor-to-motor diagonal (76 mm props need ≥ 120 mm). */
    p->arm_m = QA_R(0.065);

    /* ω_max: 3600 KV × ≈ 15 V loaded 4S ≈ 54 krpm unloaded; ≈ 80 % under a 3-inch
     * tri-blade load ≈ 43 krpm ≈ 4500 rad/s. Max thrust per motor ≈ 470 g = 4.6 N
     * (typical 1408 + 3-inch bench figures), so k = 4.6 / 4500² ≈ 2.27e-7, i.e. a prop
     * thrust coefficient C_T = k (2π)² / (ρ D⁴) ≈ 0.22 (D = 0.0762 m, ρ = 1.2).
     * Max thrust 4 × 4.6 = 18.4 N ≈ 4.2 × weight; hover ω ≈ 2205 rad/s = 0.49 ω_max. */
    p->k_thrust = QA_R(2.27e-7);
    p->omega_max_rad_s = QA_R(4500.0);
    /* Idle (Betaflight dshot_idle_value ≈ 5.5 %) ≈ 10 % of ω_max: 450 rad/s, thrust
     * 0.18 N in total (4 % of weight). Hover command (2205 − 450)/4050 ≈ 0.43. */
    p->omega_min_rad_s = QA_R(450.0);

    /* Yaw moment: c/k = C_Q D / C_T ≈ 0.006 m for small multi-blade props (torque
     * to thrust ratio of a few mm, as for other micro quads): c = 0.006 k. */
    p->c_yaw = QA_R(1.362e-9);

    /* Motor + ESC small-signal time constant ≈ 20 ms (1408-class, 3-inch prop). */
    p->motor_tau_s = QA_R(0.02);

    /* Drag. Quadratic: ½ ρ C_d A with C_d A ≈ 0.01 m² sideways (EQUATIONS.md §8 wind
     * default) → 0.006 N/(m/s)²; ≈ 0.02 m² seen from above → 0.012. Linear (rotor
     * drag / blade flapping, proportional to airspeed at hover thrust): ≈ 0.07 1/s
     * mass-normalised sideways → 0.03 N/(m/s); 0.05 vertically. Rotational damping
     * off (the angle-mode inner loop dominates it). */
    p->drag_lin[0] = QA_R(0.03);
    p->drag_lin[1] = QA_R(0.03);
    p->drag_lin[2] = QA_R(0.05);
    p->drag_quad[0] = QA_R(0.006);
    p->drag_quad[1] = QA_R(0.006);
    p->drag_quad[2] = QA_R(0.012);
    for (i = 0; i < 3; i++) p->drag_rot[i] = QA_R(0.0);

    (void)qa_rigid_params_set_frame(p, QA_FRAME_X);
    return qa_rigid_params_init(p);
}

qa_status qa_rigid_params_init(qa_rigid_params *p)
{
    qa_real (*I)[3];
    qa_real a, b, c, d, e, f, det, m1, m2, tr, r;
    int i, j;
    if (!p) return QA_ERR_NULL;
    p->initialized = 0;

    if (!qa_isfinite(p->mass_kg) || !qa_all_finite(p->inertia_kgm2[0], 3) ||
        !qa_all_finite(p->inertia_kgm2[1], 3) || !qa_all_finite(p->inertia_kgm2[2], 3) ||
        !qa_isfinite(p->arm_m) || !qa_isfinite(p->k_thrust) || !qa_isfinite(p->c_yaw) ||
        !qa_isfinite(p->motor_tau_s) || !qa_isfinite(p->omega_min_rad_s) ||
        !qa_isfinite(p->omega_max_rad_s) || !qa_all_finite(p->drag_lin, 3) ||
        !qa_all_finite(p->drag_quad, 3) || !qa_all_finite(p->drag_rot, 3))
        return QA_ERR_NONFINITE;
    if (!(p->mass_kg > 0) || !(p->arm_m > 0) || !(p->k_thrust > 0) || !(p->c_yaw > 0))
        return QA_ERR_PARAM;
    if (p->frame != QA_FRAME_X && p->frame != QA_FRAME_PLUS) return QA_ERR_PARAM;
    for (i = 0; i < 4; i++)
        if (p->spin_dir[i] != QA_SPIN_CW && p->spin_dir[i] != QA_SPIN_CCW) return QA_ERR_PARAM;
    if (p->motor_tau_s < 0) return QA_ERR_PARAM;
    if (p->omega_min_rad_s < 0 || !(p->omega_max_rad_s > p->omega_min_rad_s)) return QA_ERR_PARAM;
    for (i = 0; i < 3; i++)
        if (p->drag_lin[i] < 0 || p->drag_quad[i] < 0 || p->drag_rot[i] < 0) return QA_ERR_PARAM;

    /* Inertia: symmetric (to 1e-6 of its trace) and positive definite (Sylvester:
     * leading principal minors > 0), then the inverse by the adjugate. */
    I = p->inertia_kgm2;
    tr = I[0][0] + I[1][1] + I[2][2];
    if (!(tr > 0)) return QA_ERR_PARAM;
    if (QA_FABS(I[0][1] - I[1][0]) > QA_R(1e-6) * tr || QA_FABS(I[0][2] - I[2][0]) > QA_R(1e-6) * tr ||
        QA_FABS(I[1][2] - I[2][1]) > QA_R(1e-6) * tr)
        return QA_ERR_PARAM;
    a = I[0][0]; b = QA_R(0.5) * (I[0][1] + I[1][0]); c = QA_R(0.5) * (I[0][2] + I[2][0]);
    d = I[1][1]; e = QA_R(0.5) * (I[1][2] + I[2][1]); f = I[2][2];
    m1 = a;
    m2 = a * d - b * b;
    det = a * (d * f - e * e) - b * (b * f - e * c) + c * (b * e - d * c);
    /* minors relative to the scale of the matrix, so a rounding-level det is rejected */
    if (!(m1 > 0) || !(m2 > QA_R(1e-9) * tr * tr) || !(det > QA_R(1e-9) * tr * tr * tr))
        return QA_ERR_PARAM;
    p->inertia_inv[0][0] = (d * f - e * e) / det;
    p->inertia_inv[0][1] = (c * e - b * f) / det;
    p->inertia_inv[0][2] = (b * e - c * d) / det;
    p->inertia_inv[1][1] = (a * f - c * c) / det;
    p->inertia_inv[1][2] = (b * c - a * e) / det;
    p->inertia_inv[2][2] = (a * d - b * b) / det;
    p->inertia_inv[1][0] = p->inertia_inv[0][1];
    p->inertia_inv[2][0] = p->inertia_inv[0][2];
    p->inertia_inv[2][1] = p->inertia_inv[1][2];

    /* Rotor positions (body FLU). X: at ±45°, (±L/√2, ±L/√2); plus: on the axes. */
    r = p->arm_m;
    if (p->frame == QA_FRAME_X) {
        qa_real h = r * QA_SQRT(QA_R(0.5));
        p->rotor_pos_m[0][0] = -h; p->rotor_pos_m[0][1] = -h; /* rear-right */
        p->rotor_pos_m[1][0] = h;  p->rotor_pos_m[1][1] = -h; /* front-right */
        p->rotor_pos_m[2][0] = -h; p->rotor_pos_m[2][1] = h;  /* rear-left */
        p->rotor_pos_m[3][0] = h;  p->rotor_pos_m[3][1] = h;  /* front-left */
    } else {
        p->rotor_pos_m[0][0] = -r;         p->rotor_pos_m[0][1] = QA_R(0.0); /* rear */
        p->rotor_pos_m[1][0] = QA_R(0.0);  p->rotor_pos_m[1][1] = -r;        /* right */
        p->rotor_pos_m[2][0] = QA_R(0.0);  p->rotor_pos_m[2][1] = r;         /* left */
        p->rotor_pos_m[3][0] = r;          p->rotor_pos_m[3][1] = QA_R(0.0); /* front */
    }
    /* Allocation: τ = Σ r_i × (0, 0, f_i) = Σ (y_i f_i, −x_i f_i, 0); the rotor's air
     * drag torque reacts on the body opposite to its spin: τz,i = −s_i c ω_i². */
    for (j = 0; j < 4; j++) {
        p->alloc[0][j] = p->k_thrust;
        p->alloc[1][j] = p->k_thrust * p->rotor_pos_m[j][1];
        p->alloc[2][j] = -p->k_thrust * p->rotor_pos_m[j][0];
        p->alloc[3][j] = -(qa_real)p->spin_dir[j] * p->c_yaw;
    }
    {
        /* copy: C99 will not pass a non-const 2-D array to a const parameter */
        qa_real A[4][4];
        for (i = 0; i < 4; i++)
            for (j = 0; j < 4; j++) A[i][j] = p->alloc[i][j];
        if (!mat4_inverse((const qa_real(*)[4])A, p->alloc_inv)) return QA_ERR_PARAM;
    }
    p->initialized = 1;
    return QA_OK;
}

/* ---------- allocation ---------- */

qa_status qa_rigid_alloc_forward(const qa_rigid_params *p, const qa_real omega_sq[4],
                                 qa_real wrench[4])
{
    int i;
    if (!p || !omega_sq || !wrench) return QA_ERR_NULL;
    if (!p->initialized) return QA_ERR_PARAM;
    for (i = 0; i < 4; i++)
        wrench[i] = p->alloc[i][0] * omega_sq[0] + p->alloc[i][1] * omega_sq[1] +
                    p->alloc[i][2] * omega_sq[2] + p->alloc[i][3] * omega_sq[3];
    return qa_all_finite(wrench, 4) ? QA_OK : QA_ERR_NONFINITE;
}

qa_status qa_rigid_alloc_inverse(const qa_rigid_params *p, const qa_real wrench[4],
                                 qa_real omega_sq[4], int *clamped)
{
    int i, n = 0;
    if (clamped) *clamped = 0;
    if (!p || !wrench || !omega_sq) return QA_ERR_NULL;
    if (!p->initialized) return QA_ERR_PARAM;
    if (!qa_all_finite(wrench, 4)) {
        for (i = 0; i < 4; i++) omega_sq[i] = QA_R(0.0);
        return QA_ERR_NONFINITE;
    }
    for (i = 0; i < 4; i++) {
        qa_real v = p->alloc_inv[i][0] * wrench[0] + p->alloc_inv[i][1] * wrench[1] +
                    p->alloc_inv[i][2] * wrench[2] + p->alloc_inv[i][3] * wrench[3];
        if (v < 0) { v = QA_R(0.0); n++; } /* a rotor cannot push down */
        omega_sq[i] = v;
    }
    if (clamped) *clamped = n;
    return QA_OK;
}

qa_status qa_rigid_cmd_to_omega(const qa_rigid_params *p, const qa_real cmd[4],
                                qa_real omega_cmd[4])
{
    int i;
    if (!p || !cmd || !omega_cmd) return QA_ERR_NULL;
    for (i = 0; i < 4; i++) {
        qa_real u = qa_isfinite(cmd[i]) ? qa_clamp(cmd[i], QA_R(0.0), QA_R(1.0)) : QA_R(0.0);
        omega_cmd[i] = p->omega_min_rad_s + (p->omega_max_rad_s - p->omega_min_rad_s) * u;
    }
    return QA_OK;
}

qa_status qa_rigid_omega_to_cmd(const qa_rigid_params *p, const qa_real omega[4],
                                qa_real cmd[4])
{
    int i;
    qa_real span;
    if (!p || !omega || !cmd) return QA_ERR_NULL;
    span = p->omega_max_rad_s - p->omega_min_rad_s;
    if (!(span > 0)) return QA_ERR_PARAM;
    for (i = 0; i < 4; i++)
        cmd[i] = qa_isfinite(omega[i])
                     ? qa_clamp((omega[i] - p->omega_min_rad_s) / span, QA_R(0.0), QA_R(1.0))
                     : QA_R(0.0);
    return QA_OK;
}

/* ---------- state ---------- */

qa_status qa_rigid_state_init(const qa_rigid_params *p, qa_rigid_state *s,
                              const qa_real pos_m[3], qa_real yaw_rad)
{
    int i;
    if (!p || !s) return QA_ERR_NULL;
    if (!p->initialized) return QA_ERR_PARAM;
    if (!qa_isfinite(yaw_rad) || (pos_m && !qa_all_finite(pos_m, 3))) return QA_ERR_NONFINITE;
    for (i = 0; i < 3; i++) {
        s->pos_m[i] = pos_m ? pos_m[i] : QA_R(0.0);
        s->vel_m_s[i] = QA_R(0.0);
        s->rates_rad_s[i] = QA_R(0.0);
    }
    /* yaw-only quaternion: qz(ψ) = (cos ψ/2, 0, 0, sin ψ/2) */
    s->quat[0] = QA_COS(QA_R(0.5) * yaw_rad);
    s->quat[1] = QA_R(0.0);
    s->quat[2] = QA_R(0.0);
    s->quat[3] = QA_SIN(QA_R(0.5) * yaw_rad);
    for (i = 0; i < 4; i++) s->omega_rad_s[i] = p->omega_min_rad_s;
    return QA_OK;
}

qa_status qa_rigid_state_hover(const qa_rigid_params *p, qa_rigid_state *s,
                               const qa_real pos_m[3], qa_real yaw_rad)
{
    qa_real w[4], w2[4];
    int i, clamped = 0;
    qa_status st = qa_rigid_state_init(p, s, pos_m, yaw_rad);
    if (st != QA_OK) return st;
    w[0] = p->mass_kg * QA_G; /* F = m g, τ = 0 */
    w[1] = w[2] = w[3] = QA_R(0.0);
    st = qa_rigid_alloc_inverse(p, w, w2, &clamped);
    if (st != QA_OK) return st;
    if (clamped) return QA_ERR_PARAM;
    for (i = 0; i < 4; i++) {
        qa_real om = QA_SQRT(w2[i]);
        if (om < p->omega_min_rad_s || om > p->omega_max_rad_s) return QA_ERR_PARAM;
        s->omega_rad_s[i] = om;
    }
    return QA_OK;
}

/* ---------- dynamics ---------- */

/* ẋ for x = (pos, vel, quat, rates) with rotor speeds om and clean wind. Also returns
 * the forces/torques in out (may be NULL). */
static void deriv_core(const qa_rigid_params *p, const qa_real x[NX], const qa_real om[4],
                       const qa_real wind[3], qa_real dx[NX], qa_rigid_outputs *out)
{
    const qa_real *v = x + 3, *q = x + 6, *W = x + 10;
    qa_real R[9], w2[4], wr[4], vrel_w[3], vrel_b[3], fb[3], fw[3], tau[3], Iw[3], rhs[3];
    qa_real fdrag[3], tdrag[3], speed;
    int i;

    for (i = 0; i < 4; i++) w2[i] = om[i] * om[i];
    for (i = 0; i < 4; i++)
        wr[i] = p->alloc[i][0] * w2[0] + p->alloc[i][1] * w2[1] + p->alloc[i][2] * w2[2] +
                p->alloc[i][3] * w2[3];

    quat_rotm_raw(q, R);
    /* body-frame air-relative velocity v_rel = Rᵀ (v − v_wind) */
    for (i = 0; i < 3; i++) vrel_w[i] = v[i] - wind[i];
    mat3T_vec(R, vrel_w, vrel_b);
    speed = QA_SQRT(vrel_b[0] * vrel_b[0] + vrel_b[1] * vrel_b[1] + vrel_b[2] * vrel_b[2]);
    for (i = 0; i < 3; i++) {
        fdrag[i] = -(p->drag_lin[i] * vrel_b[i] + p->drag_quad[i] * speed * vrel_b[i]);
        tdrag[i] = -p->drag_rot[i] * W[i];
    }
    /* body force: thrust along +z plus drag */
    fb[0] = fdrag[0];
    fb[1] = fdrag[1];
    fb[2] = wr[0] + fdrag[2];
    mat3_vec(R, fb, fw);

    /* ṗ = v; v̇ = R f_b / m − g e3 */
    for (i = 0; i < 3; i++) {
        dx[i] = v[i];
        dx[3 + i] = fw[i] / p->mass_kg;
    }
    dx[5] -= QA_G;

    /* q̇ = ½ q ⊗ (0, Ω) */
    dx[6] = QA_R(-0.5) * (q[1] * W[0] + q[2] * W[1] + q[3] * W[2]);
    dx[7] = QA_R(0.5) * (q[0] * W[0] + q[2] * W[2] - q[3] * W[1]);
    dx[8] = QA_R(0.5) * (q[0] * W[1] + q[3] * W[0] - q[1] * W[2]);
    dx[9] = QA_R(0.5) * (q[0] * W[2] + q[1] * W[1] - q[2] * W[0]);

    /* Ω̇ = I⁻¹ (τ − Ω × I Ω) */
    for (i = 0; i < 3; i++) tau[i] = wr[1 + i] + tdrag[i];
    mat33_vec(p->inertia_kgm2, W, Iw);
    rhs[0] = tau[0] - (W[1] * Iw[2] - W[2] * Iw[1]);
    rhs[1] = tau[1] - (W[2] * Iw[0] - W[0] * Iw[2]);
    rhs[2] = tau[2] - (W[0] * Iw[1] - W[1] * Iw[0]);
    mat33_vec(p->inertia_inv, rhs, dx + 10);

    if (out) {
        out->thrust_n = wr[0];
        for (i = 0; i < 3; i++) {
            out->torque_body_nm[i] = wr[1 + i];
            out->drag_force_body_n[i] = fdrag[i];
            out->drag_torque_body_nm[i] = tdrag[i];
            out->specific_force_body[i] = fb[i] / p->mass_kg;
            out->accel_world[i] = dx[3 + i];
            out->ang_accel_body[i] = dx[10 + i];
        }
    }
}

static void state_pack(const qa_rigid_state *s, qa_real x[NX])
{
    int i;
    for (i = 0; i < 3; i++) {
        x[i] = s->pos_m[i];
        x[3 + i] = s->vel_m_s[i];
        x[10 + i] = s->rates_rad_s[i];
    }
    for (i = 0; i < 4; i++) x[6 + i] = s->quat[i];
}

static void state_unpack(const qa_real x[NX], qa_rigid_state *s)
{
    int i;
    for (i = 0; i < 3; i++) {
        s->pos_m[i] = x[i];
        s->vel_m_s[i] = x[3 + i];
        s->rates_rad_s[i] = x[10 + i];
    }
    for (i = 0; i < 4; i++) s->quat[i] = x[6 + i];
}

static int state_finite(const qa_rigid_state *s)
{
    return qa_all_finite(s->pos_m, 3) && qa_all_finite(s->vel_m_s, 3) && qa_all_finite(s->quat, 4) &&
           qa_all_finite(s->rates_rad_s, 3) && qa_all_finite(s->omega_rad_s, 4);
}

qa_status qa_rigid_derivative(const qa_rigid_params *p, const qa_rigid_state *s,
                              const qa_real omega_cmd[4], const qa_real wind_world[3],
                              qa_rigid_state *ds)
{
    qa_real x[NX], dx[NX], om[4], wind[3];
    int i;
    if (!p || !s || !omega_cmd || !ds) return QA_ERR_NULL;
    if (!p->initialized) return QA_ERR_PARAM;
    if (!state_finite(s)) return QA_ERR_NONFINITE;
    wind_clean(wind_world, wind);
    state_pack(s, x);
    for (i = 0; i < 4; i++) om[i] = s->omega_rad_s[i];
    deriv_core(p, x, om, wind, dx, 0);
    state_unpack(dx, ds);
    for (i = 0; i < 4; i++) /* τ ω̇ = ω_cmd − ω */
        ds->omega_rad_s[i] = (p->motor_tau_s > 0)
                                 ? (clamp_omega(p, omega_cmd[i]) - s->omega_rad_s[i]) / p->motor_tau_s
                                 : QA_R(0.0);
    return QA_OK;
}

/* Exact rotor speeds at time h into the step: ω(h) = ω_c + (ω_0 − ω_c) e^{−h/τ}. */
static void rotor_at(const qa_rigid_params *p, const qa_real om0[4], const qa_real omc[4],
                     qa_real h, qa_real out[4])
{
    int i;
    qa_real a = (p->motor_tau_s > 0) ? QA_EXP(-h / p->motor_tau_s) : QA_R(0.0);
    for (i = 0; i < 4; i++)
        out[i] = qa_clamp(omc[i] + (om0[i] - omc[i]) * a, p->omega_min_rad_s, p->omega_max_rad_s);
}

qa_status qa_rigid_step_omega(const qa_rigid_params *p, qa_rigid_state *s,
                              const qa_real omega_cmd[4], const qa_real wind_world[3],
                              qa_real dt, int method)
{
    qa_real x[NX], xt[NX], k1[NX], k2[NX], k3[NX], k4[NX];
    qa_real om0[4], omc[4], om[4], wind[3];
    qa_rigid_state ns;
    int i;
    if (!p || !s || !omega_cmd) return QA_ERR_NULL;
    if (!p->initialized) return QA_ERR_PARAM;
    if (!qa_isfinite(dt) || !(dt > 0)) return QA_ERR_DT;
    if (method != QA_RIGID_EULER && method != QA_RIGID_RK4) return QA_ERR_METHOD;
    if (!state_finite(s)) return QA_ERR_NONFINITE;

    wind_clean(wind_world, wind);
    for (i = 0; i < 4; i++) {
        omc[i] = clamp_omega(p, omega_cmd[i]);
        om0[i] = qa_clamp(s->omega_rad_s[i], p->omega_min_rad_s, p->omega_max_rad_s);
    }
    state_pack(s, x);
    if (qa_quat_normalize(x + 6) != QA_OK) return QA_ERR_PARAM;

    if (method == QA_RIGID_EULER) {
        /* rotor speeds at the step start (left-point rule, consistent with Euler) */
        deriv_core(p, x, om0, wind, k1, 0);
        for (i = 0; i < NX; i++) x[i] += dt * k1[i];
        rotor_at(p, om0, omc, dt, om);
    } else {
        qa_real h2 = QA_R(0.5) * dt;
        deriv_core(p, x, om0, wind, k1, 0);
        rotor_at(p, om0, omc, h2, om);
        for (i = 0; i < NX; i++) xt[i] = x[i] + h2 * k1[i];
        deriv_core(p, xt, om, wind, k2, 0);
        for (i = 0; i < NX; i++) xt[i] = x[i] + h2 * k2[i];
        deriv_core(p, xt, om, wind, k3, 0);
        rotor_at(p, om0, omc, dt, om);
        for (i = 0; i < NX; i++) xt[i] = x[i] + dt * k3[i];
        deriv_core(p, xt, om, wind, k4, 0);
        for (i = 0; i < NX; i++)
            x[i] += dt / QA_R(6.0) * (k1[i] + QA_R(2.0) * (k2[i] + k3[i]) + k4[i]);
    }
    state_unpack(x, &ns);
    for (i = 0; i < 4; i++) ns.omega_rad_s[i] = om[i]; /* ω(dt), already evaluated for k4 */
    if (!state_finite(&ns) || qa_quat_normalize(ns.quat) != QA_OK) return QA_ERR_DIVERGED;
    *s = ns;
    return QA_OK;
}

qa_status qa_rigid_step(const qa_rigid_params *p, qa_rigid_state *s,
                        const qa_real motor_cmd[4], const qa_real wind_world[3],
                        qa_real dt, int method)
{
    qa_real omc[4];
    qa_status st;
    if (!p || !s || !motor_cmd) return QA_ERR_NULL;
    st = qa_rigid_cmd_to_omega(p, motor_cmd, omc);
    if (st != QA_OK) return st;
    return qa_rigid_step_omega(p, s, omc, wind_world, dt, method);
}

qa_status qa_rigid_outputs_eval(const qa_rigid_params *p, const qa_rigid_state *s,
                                const qa_real wind_world[3], qa_rigid_outputs *out)
{
    qa_real x[NX], dx[NX], wind[3];
    if (!p || !s || !out) return QA_ERR_NULL;
    if (!p->initialized) return QA_ERR_PARAM;
    if (!state_finite(s)) return QA_ERR_NONFINITE;
    wind_clean(wind_world, wind);
    state_pack(s, x);
    deriv_core(p, x, s->omega_rad_s, wind, dx, out);
    return QA_OK;
}

/* ---------- attitude conversions ---------- */

qa_status qa_quat_normalize(qa_real q[4])
{
    qa_real n;
    if (!q) return QA_ERR_NULL;
    n = QA_SQRT(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]);
    if (!qa_isfinite(n) || !(n > 0)) {
        q[0] = QA_R(1.0);
        q[1] = q[2] = q[3] = QA_R(0.0);
        return QA_ERR_PARAM;
    }
    q[0] /= n; q[1] /= n; q[2] /= n; q[3] /= n;
    return QA_OK;
}

qa_status qa_quat_to_rotm(const qa_real q[4], qa_real R[9])
{
    if (!q || !R) return QA_ERR_NULL;
    if (!qa_all_finite(q, 4)) return QA_ERR_NONFINITE;
    if (!(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3] > 0)) return QA_ERR_PARAM;
    quat_rotm_raw(q, R);
    return QA_OK;
}

qa_status qa_rotm_to_quat(const qa_real R[9], qa_real q[4])
{
    qa_real tr, s;
    if (!R || !q) return QA_ERR_NULL;
    if (!qa_all_finite(R, 9)) return QA_ERR_NONFINITE;
    /* Shepperd: divide by the largest of 4w², 4x², 4y², 4z² for accuracy */
    tr = R[0] + R[4] + R[8];
    if (tr >= R[0] && tr >= R[4] && tr >= R[8]) {
        s = QA_SQRT(QA_R(1.0) + tr) * QA_R(2.0); /* 4w */
        q[0] = QA_R(0.25) * s;
        q[1] = (R[7] - R[5]) / s;
        q[2] = (R[2] - R[6]) / s;
        q[3] = (R[3] - R[1]) / s;
    } else if (R[0] >= R[4] && R[0] >= R[8]) {
        s = QA_SQRT(QA_R(1.0) + R[0] - R[4] - R[8]) * QA_R(2.0); /* 4x */
        q[0] = (R[7] - R[5]) / s;
        q[1] = QA_R(0.25) * s;
        q[2] = (R[1] + R[3]) / s;
        q[3] = (R[2] + R[6]) / s;
    } else if (R[4] >= R[8]) {
        s = QA_SQRT(QA_R(1.0) + R[4] - R[0] - R[8]) * QA_R(2.0); /* 4y */
        q[0] = (R[2] - R[6]) / s;
        q[1] = (R[1] + R[3]) / s;
        q[2] = QA_R(0.25) * s;
        q[3] = (R[5] + R[7]) / s;
    } else {
        s = QA_SQRT(QA_R(1.0) + R[8] - R[0] - R[4]) * QA_R(2.0); /* 4z */
        q[0] = (R[3] - R[1]) / s;
        q[1] = (R[2] + R[6]) / s;
        q[2] = (R[5] + R[7]) / s;
        q[3] = QA_R(0.25) * s;
    }
    if (q[0] < 0) { q[0] = -q[0]; q[1] = -q[1]; q[2] = -q[2]; q[3] = -q[3]; }
    return qa_quat_normalize(q) == QA_OK ? QA_OK : QA_ERR_PARAM;
}

qa_status qa_quat_to_eta(const qa_real q[4], qa_real eta[3])
{
    qa_real u[4], sp;
    int i;
    if (!q || !eta) return QA_ERR_NULL;
    if (!qa_all_finite(q, 4)) return QA_ERR_NONFINITE;
    for (i = 0; i < 4; i++) u[i] = q[i];
    if (qa_quat_normalize(u) != QA_OK) return QA_ERR_PARAM;
    /* from R = Rz Ry Rx: R20 = −sθ, R21 = cθ sφ, R22 = cθ cφ, R10 = sψ cθ, R00 = cψ cθ */
    sp = QA_R(2.0) * (u[0] * u[2] - u[3] * u[1]);
    eta[0] = QA_ATAN2(QA_R(2.0) * (u[0] * u[3] + u[1] * u[2]),
                      QA_R(1.0) - QA_R(2.0) * (u[2] * u[2] + u[3] * u[3]));
    eta[1] = QA_ASIN(qa_clamp(sp, QA_R(-1.0), QA_R(1.0)));
    eta[2] = QA_ATAN2(QA_R(2.0) * (u[0] * u[1] + u[2] * u[3]),
                      QA_R(1.0) - QA_R(2.0) * (u[1] * u[1] + u[2] * u[2]));
    return QA_OK;
}

qa_status qa_eta_to_quat(const qa_real eta[3], qa_real q[4])
{
    qa_real cy, sy, cp, sp, cr, sr;
    if (!eta || !q) return QA_ERR_NULL;
    if (!qa_all_finite(eta, 3)) return QA_ERR_NONFINITE;
    cy = QA_COS(QA_R(0.5) * eta[0]); sy = QA_SIN(QA_R(0.5) * eta[0]);
    cp = QA_COS(QA_R(0.5) * eta[1]); sp = QA_SIN(QA_R(0.5) * eta[1]);
    cr = QA_COS(QA_R(0.5) * eta[2]); sr = QA_SIN(QA_R(0.5) * eta[2]);
    /* qz(ψ) ⊗ qy(θ) ⊗ qx(φ) */
    q[0] = cr * cp * cy + sr * sp * sy;
    q[1] = sr * cp * cy - cr * sp * sy;
    q[2] = cr * sp * cy + sr * cp * sy;
    q[3] = cr * cp * sy - sr * sp * cy;
    return QA_OK;
}

qa_status qa_eta_to_rotm(const qa_real eta[3], qa_real R[9])
{
    qa_real cps, sps, cth, sth, cph, sph;
    if (!eta || !R) return QA_ERR_NULL;
    if (!qa_all_finite(eta, 3)) return QA_ERR_NONFINITE;
    cps = QA_COS(eta[0]); sps = QA_SIN(eta[0]);
    cth = QA_COS(eta[1]); sth = QA_SIN(eta[1]);
    cph = QA_COS(eta[2]); sph = QA_SIN(eta[2]);
    /* Rz(ψ) Ry(θ) Rx(φ); its third column is R e3 of eqs. (1)–(3) */
    R[0] = cps * cth;
    R[1] = cps * sth * sph - sps * cph;
    R[2] = cps * sth * cph + sps * sph;
    R[3] = sps * cth;
    R[4] = sps * sth * sph + cps * cph;
    R[5] = sps * sth * cph - cps * sph;
    R[6] = -sth;
    R[7] = cth * sph;
    R[8] = cth * cph;
    return QA_OK;
}

qa_status qa_body_rates_to_eta_dot(const qa_real eta[3], const qa_real rates[3],
                                   qa_real eta_dot[3])
{
    qa_real cth, sph, cph, a;
    if (!eta || !rates || !eta_dot) return QA_ERR_NULL;
    if (!qa_all_finite(eta, 3) || !qa_all_finite(rates, 3)) return QA_ERR_NONFINITE;
    cth = QA_COS(eta[1]);
    sph = QA_SIN(eta[2]);
    cph = QA_COS(eta[2]);
    if (QA_FABS(cth) < QA_R(1e-6)) return QA_ERR_PARAM;
    /* ZYX kinematics: φ̇ = p + (q sφ + r cφ) tθ, θ̇ = q cφ − r sφ, ψ̇ = (q sφ + r cφ)/cθ */
    a = rates[1] * sph + rates[2] * cph;
    eta_dot[0] = a / cth;
    eta_dot[1] = rates[1] * cph - rates[2] * sph;
    eta_dot[2] = rates[0] + a * QA_SIN(eta[1]) / cth;
    return QA_OK;
}

int qa_rigid_ground_contact(qa_rigid_state *s, qa_real ground_z_m, int level)
{
    int i;
    /* resting on the plane counts as contact; lifting off from it does not */
    if (!s || !(s->pos_m[2] < ground_z_m || (s->pos_m[2] == ground_z_m && s->vel_m_s[2] <= 0))) return 0;
    s->pos_m[2] = ground_z_m;
    for (i = 0; i < 3; i++) s->vel_m_s[i] = QA_R(0.0);
    if (level) {
        qa_real eta[3];
        if (qa_quat_to_eta(s->quat, eta) != QA_OK) eta[0] = QA_R(0.0);
        eta[1] = QA_R(0.0);
        eta[2] = QA_R(0.0);
        (void)qa_eta_to_quat(eta, s->quat);
        for (i = 0; i < 3; i++) s->rates_rad_s[i] = QA_R(0.0);
    }
    return 1;
}
