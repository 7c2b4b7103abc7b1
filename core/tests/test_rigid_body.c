/* Tests of the rigid-body quadrotor (rigid_body.c): conventions, allocation, trim,
 * conservation laws, actuator lag, drag and robustness to non-finite inputs. */
#include "quadadrc/rigid_body.h"
#include "qa_test.h"

static double norm3(const double v[3]) { return sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]); }

static double qnorm(const qa_real q[4])
{
    return sqrt((double)(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]));
}

static int sgn(double v) { return (v > 0) - (v < 0); }

/* Given: the defaults. Then: they validate and meet the documented design targets. */
static void test_defaults(void)
{
    qa_rigid_params p;
    double w_hover, fmax, hover_frac;
    CHECK(qa_rigid_params_default(&p) == QA_OK);
    CHECK(p.initialized == 1);
    CHECK_NEAR(p.mass_kg, 0.45, 1e-15);
    fmax = 4.0 * p.k_thrust * p.omega_max_rad_s * p.omega_max_rad_s;
    CHECK(fmax >= 4.0 * p.mass_kg * QA_G && fmax <= 5.0 * p.mass_kg * QA_G); /* T/W 4–5 */
    w_hover = sqrt(p.mass_kg * QA_G / (4.0 * p.k_thrust));
    hover_frac = (w_hover - p.omega_min_rad_s) / (p.omega_max_rad_s - p.omega_min_rad_s);
    CHECK(hover_frac >= 0.40 && hover_frac <= 0.50);
    /* inverse inertia really is the inverse */
    {
        int i, j, l;
        for (i = 0; i < 3; i++)
            for (j = 0; j < 3; j++) {
                double s = 0;
                for (l = 0; l < 3; l++) s += p.inertia_kgm2[i][l] * p.inertia_inv[l][j];
                CHECK_NEAR(s, i == j ? 1.0 : 0.0, 1e-12);
            }
    }
    /* Betaflight QUADX props-in: RR CW, FR CCW, RL CCW, FL CW */
    CHECK(p.spin_dir[0] == QA_SPIN_CW && p.spin_dir[1] == QA_SPIN_CCW &&
          p.spin_dir[2] == QA_SPIN_CCW && p.spin_dir[3] == QA_SPIN_CW);
}

/* The torque pattern of each motor equals Betaflight's mixer tables (roll, pitch
 * columns as they are; yaw column negated because Betaflight yaw is clockwise-positive
 * seen from above, FLU yaw counter-clockwise-positive). */
static void test_mixer_signs(void)
{
    /* Betaflight mixerQuadX rows {roll, pitch, yaw}: REAR_R, FRONT_R, REAR_L, FRONT_L */
    static const int bf_x[4][3] = {{-1, 1, -1}, {-1, -1, 1}, {1, 1, 1}, {1, -1, -1}};
    /* Betaflight mixerQuadP rows: REAR, RIGHT, LEFT, FRONT */
    static const int bf_p[4][3] = {{0, 1, -1}, {-1, 0, 1}, {1, 0, 1}, {0, -1, -1}};
    qa_rigid_params p;
    int frame, m;
    for (frame = 0; frame < 2; frame++) {
        CHECK(qa_rigid_params_default(&p) == QA_OK);
        CHECK(qa_rigid_params_set_frame(&p, frame) == QA_OK);
        CHECK(qa_rigid_params_init(&p) == QA_OK);
        for (m = 0; m < 4; m++) {
            qa_real w2[4] = {0, 0, 0, 0}, wr[4];
            const int *bf = frame == QA_FRAME_X ? bf_x[m] : bf_p[m];
            w2[m] = QA_R(1e6);
            CHECK(qa_rigid_alloc_forward(&p, w2, wr) == QA_OK);
            CHECK_NEAR(wr[0], p.k_thrust * 1e6, 1e-15);
            CHECK(sgn(wr[1]) == bf[0]);
            CHECK(sgn(wr[2]) == bf[1]);
            CHECK(sgn(wr[3]) == -bf[2]);
            /* lever arm: |τx|, |τy| = k ω² L/√2 (X) or k ω² L (+) */
            if (frame == QA_FRAME_X) {
                CHECK_NEAR(fabs(wr[1]), p.k_thrust * 1e6 * p.arm_m / sqrt(2.0), 1e-15);
                CHECK_NEAR(fabs(wr[2]), p.k_thrust * 1e6 * p.arm_m / sqrt(2.0), 1e-15);
            } else {
                CHECK_NEAR(fabs(wr[1]) + fabs(wr[2]), p.k_thrust * 1e6 * p.arm_m, 1e-15);
            }
            CHECK_NEAR(fabs(wr[3]), p.c_yaw * 1e6, 1e-18);
        }
    }
}

/* F, τ → ω² → the same F, τ (X and +), and the clamp flag for infeasible wrenches. */
static void test_allocation_round_trip(void)
{
    static const double wrenches[5][4] = {
        {4.4145, 0.0, 0.0, 0.0},
        {4.0, 0.01, -0.02, 0.003},
        {8.0, -0.05, 0.04, -0.005},
        {2.0, 0.0, 0.0, 0.002},
        {15.0, 0.1, 0.1, 0.01}};
    qa_rigid_params p;
    int frame, n, i, clamped;
    for (frame = 0; frame < 2; frame++) {
        CHECK(qa_rigid_params_default(&p) == QA_OK);
        CHECK(qa_rigid_params_set_frame(&p, frame) == QA_OK);
        CHECK(qa_rigid_params_init(&p) == QA_OK);
        for (n = 0; n < 5; n++) {
            qa_real w[4], w2[4], back[4];
            for (i = 0; i < 4; i++) w[i] = (qa_real)wrenches[n][i];
            CHECK(qa_rigid_alloc_inverse(&p, w, w2, &clamped) == QA_OK);
            CHECK(clamped == 0);
            CHECK(qa_rigid_alloc_forward(&p, w2, back) == QA_OK);
            for (i = 0; i < 4; i++) CHECK_NEAR(back[i], w[i], 1e-12);
        }
        /* a roll torque too large for the thrust needs negative ω² on one side */
        {
            qa_real w[4] = {QA_R(0.1), QA_R(0.05), QA_R(0.0), QA_R(0.0)}, w2[4];
            CHECK(qa_rigid_alloc_inverse(&p, w, w2, &clamped) == QA_OK);
            /* X: both right rotors go negative; +: only the right one */
            CHECK(clamped == (frame == QA_FRAME_X ? 2 : 1));
            for (i = 0; i < 4; i++) CHECK(w2[i] >= 0);
        }
        /* non-finite wrench: error, zero output */
        {
            qa_real w[4] = {QA_R(1.0), QA_R(0.0), QA_R(0.0), QA_R(0.0)}, w2[4] = {1, 1, 1, 1};
            w[2] = (qa_real)NAN;
            CHECK(qa_rigid_alloc_inverse(&p, w, w2, &clamped) == QA_ERR_NONFINITE);
            for (i = 0; i < 4; i++) CHECK(w2[i] == 0);
        }
    }
}

/* Quaternion ↔ ZYX Euler ↔ rotation matrix, and R e3 equal to eqs. (1)–(3). */
static void test_attitude_conversions(void)
{
    static const double etas[5][3] = {
        {0.3, 0.2, 0.1}, {-2.5, -1.2, 2.9}, {3.0, 0.01, -0.7}, {0.0, 0.0, 0.0}, {1.0, -0.5, 0.5}};
    int n, i, j;
    for (n = 0; n < 5; n++) {
        qa_real eta[3], q[4], R1[9], R2[9], back[3], q2[4];
        double cps, sps, cth, sth, cph, sph;
        for (i = 0; i < 3; i++) eta[i] = (qa_real)etas[n][i];
        CHECK(qa_eta_to_quat(eta, q) == QA_OK);
        CHECK_NEAR(qnorm(q), 1.0, 1e-15);
        CHECK(qa_quat_to_eta(q, back) == QA_OK);
        for (i = 0; i < 3; i++) CHECK_NEAR(back[i], eta[i], 1e-12);
        CHECK(qa_quat_to_rotm(q, R1) == QA_OK);
        CHECK(qa_eta_to_rotm(eta, R2) == QA_OK);
        for (i = 0; i < 3; i++)
            for (j = 0; j < 3; j++) CHECK_NEAR(R1[3 * i + j], R2[3 * i + j], 1e-15);
        /* third column of R = thrust direction of eqs. (1)–(3) */
        cps = cos(eta[0]); sps = sin(eta[0]);
        cth = cos(eta[1]); sth = sin(eta[1]);
        cph = cos(eta[2]); sph = sin(eta[2]);
        CHECK_NEAR(R1[2], cps * sth * cph + sps * sph, 1e-15);
        CHECK_NEAR(R1[5], sps * sth * cph - cps * sph, 1e-15);
        CHECK_NEAR(R1[8], cth * cph, 1e-15);
        /* R → q → R */
        CHECK(qa_rotm_to_quat(R1, q2) == QA_OK);
        CHECK(qa_quat_to_rotm(q2, R2) == QA_OK);
        for (i = 0; i < 3; i++)
            for (j = 0; j < 3; j++) CHECK_NEAR(R1[3 * i + j], R2[3 * i + j], 1e-14);
        CHECK_NEAR(fabs(q2[0] * q[0] + q2[1] * q[1] + q2[2] * q[2] + q2[3] * q[3]), 1.0, 1e-14);
    }
    /* Euler rates: body roll rate alone at level attitude is φ̇; at θ = 0.3 a body yaw
     * rate r gives ψ̇ = r cφ / cθ */
    {
        qa_real eta[3] = {QA_R(0.0), QA_R(0.3), QA_R(0.0)}, w[3] = {0, 0, QA_R(1.0)}, ed[3];
        CHECK(qa_body_rates_to_eta_dot(eta, w, ed) == QA_OK);
        CHECK_NEAR(ed[0], 1.0 / cos(0.3), 1e-15);
        CHECK_NEAR(ed[1], 0.0, 1e-15);
        CHECK_NEAR(ed[2], tan(0.3), 1e-15);
        eta[1] = QA_R(1.5707963267948966);
        CHECK(qa_body_rates_to_eta_dot(eta, w, ed) == QA_ERR_PARAM);
    }
    /* zero quaternion is rejected and becomes identity */
    {
        qa_real q[4] = {0, 0, 0, 0};
        CHECK(qa_quat_normalize(q) == QA_ERR_PARAM);
        CHECK(q[0] == 1 && q[1] == 0 && q[2] == 0 && q[3] == 0);
    }
}

/* Given a body pitched by θ > 0 (FLU: nose down) with thrust F, the acceleration is
 * eqs. (1)–(3) with ξx = ξy = 0, ξz = −g; positive θ alone accelerates +x. */
static void test_pitch_accelerates_plus_x(void)
{
    qa_rigid_params p;
    qa_rigid_state s, ds;
    qa_real eta[3] = {QA_R(0.3), QA_R(0.2), QA_R(0.1)};
    qa_real w[4], w2[4];
    double F = 1.2 * 0.45 * 9.81, cps, sps, cth, sth, cph, sph, m;
    int i, clamped;
    CHECK(qa_rigid_params_default(&p) == QA_OK);
    m = p.mass_kg;
    CHECK(qa_rigid_state_init(&p, &s, 0, 0) == QA_OK);
    w[0] = (qa_real)F; w[1] = w[2] = w[3] = 0;
    CHECK(qa_rigid_alloc_inverse(&p, w, w2, &clamped) == QA_OK);
    for (i = 0; i < 4; i++) s.omega_rad_s[i] = QA_SQRT(w2[i]);
    CHECK(qa_eta_to_quat(eta, s.quat) == QA_OK);
    CHECK(qa_rigid_derivative(&p, &s, s.omega_rad_s, 0, &ds) == QA_OK);
    cps = cos(eta[0]); sps = sin(eta[0]); cth = cos(eta[1]); sth = sin(eta[1]);
    cph = cos(eta[2]); sph = sin(eta[2]);
    CHECK_NEAR(ds.vel_m_s[0], F / m * (cps * sth * cph + sps * sph), 1e-12);
    CHECK_NEAR(ds.vel_m_s[1], F / m * (sps * sth * cph - cps * sph), 1e-12);
    CHECK_NEAR(ds.vel_m_s[2], F / m * cth * cph - 9.81, 1e-12);
    /* pitch only */
    eta[0] = 0; eta[2] = 0;
    CHECK(qa_eta_to_quat(eta, s.quat) == QA_OK);
    CHECK(qa_rigid_derivative(&p, &s, s.omega_rad_s, 0, &ds) == QA_OK);
    CHECK(ds.vel_m_s[0] > 0);
    CHECK_NEAR(ds.vel_m_s[0], F / m * sin(0.2), 1e-12);
    CHECK_NEAR(ds.vel_m_s[1], 0.0, 1e-15);
    /* roll only, φ > 0: right side down, accelerates −y per eq. (2) */
    eta[1] = 0; eta[2] = QA_R(0.2);
    CHECK(qa_eta_to_quat(eta, s.quat) == QA_OK);
    CHECK(qa_rigid_derivative(&p, &s, s.omega_rad_s, 0, &ds) == QA_OK);
    CHECK_NEAR(ds.vel_m_s[1], -F / m * sin(0.2), 1e-12);
}

/* Hover trim from the inverse allocation holds the drone still (RK4, 1 s), both with
 * rotor speeds and with [0, 1] motor commands; the accelerometer reads (0, 0, g). */
static void test_hover_trim(void)
{
    qa_rigid_params p;
    qa_rigid_state s;
    qa_rigid_outputs out;
    qa_real pos[3] = {QA_R(1.0), QA_R(-2.0), QA_R(1.0)}, omc[4], cmd[4];
    int i, k, pass;
    CHECK(qa_rigid_params_default(&p) == QA_OK);
    for (pass = 0; pass < 2; pass++) {
        CHECK(qa_rigid_state_hover(&p, &s, pos, QA_R(0.7)) == QA_OK);
        for (i = 0; i < 4; i++) omc[i] = s.omega_rad_s[i];
        CHECK(qa_rigid_omega_to_cmd(&p, omc, cmd) == QA_OK);
        if (pass == 0) CHECK_NEAR(cmd[0], 0.433, 0.01); /* documented hover command */
        for (k = 0; k < 1000; k++) {
            qa_status st = pass == 0 ? qa_rigid_step_omega(&p, &s, omc, 0, QA_R(1e-3), QA_RIGID_RK4)
                                     : qa_rigid_step(&p, &s, cmd, 0, QA_R(1e-3), QA_RIGID_RK4);
            if (st != QA_OK) { CHECK(st == QA_OK); break; }
        }
        for (i = 0; i < 3; i++) {
            CHECK_NEAR(s.pos_m[i], pos[i], 1e-9);
            CHECK_NEAR(s.vel_m_s[i], 0.0, 1e-9);
            CHECK_NEAR(s.rates_rad_s[i], 0.0, 1e-9);
        }
        CHECK_NEAR(s.quat[0], cos(0.35), 1e-9);
        CHECK_NEAR(s.quat[3], sin(0.35), 1e-9);
    }
    CHECK(qa_rigid_outputs_eval(&p, &s, 0, &out) == QA_OK);
    CHECK_NEAR(out.thrust_n, p.mass_kg * 9.81, 1e-9);
    CHECK_NEAR(out.specific_force_body[0], 0.0, 1e-9);
    CHECK_NEAR(out.specific_force_body[1], 0.0, 1e-9);
    CHECK_NEAR(out.specific_force_body[2], 9.81, 1e-9);
    for (i = 0; i < 3; i++) CHECK_NEAR(out.torque_body_nm[i], 0.0, 1e-15);
}

/* A pure roll torque at rest gives ṗ = τx / Ixx and nothing else (Ω = 0, so no
 * gyroscopic term; diagonal inertia). */
static void test_roll_torque(void)
{
    qa_rigid_params p;
    qa_rigid_state s, ds;
    qa_rigid_outputs out;
    qa_real w[4], w2[4];
    double tau = 0.005, cancel;
    int i, clamped, k;
    CHECK(qa_rigid_params_default(&p) == QA_OK);
    CHECK(qa_rigid_state_init(&p, &s, 0, 0) == QA_OK);
    w[0] = p.mass_kg * QA_G; w[1] = (qa_real)tau; w[2] = w[3] = 0;
    CHECK(qa_rigid_alloc_inverse(&p, w, w2, &clamped) == QA_OK);
    CHECK(clamped == 0);
    for (i = 0; i < 4; i++) s.omega_rad_s[i] = QA_SQRT(w2[i]);
    CHECK(qa_rigid_derivative(&p, &s, s.omega_rad_s, 0, &ds) == QA_OK);
    /* the roll torque is a difference of rotor thrusts near m g / 4 each: their rounding
     * is amplified by cancel = m g arm / τ (in float; the tolerance rule of qa_test.h) */
    cancel = (double)p.mass_kg * 9.81 * (double)p.arm_m / tau;
    CHECK_NEAR_N(ds.rates_rad_s[0], tau / 5e-4, 1e-10, QA_TEST_OPS * cancel); /* 10 rad/s² */
    CHECK_NEAR(ds.rates_rad_s[1], 0.0, 1e-12);
    CHECK_NEAR(ds.rates_rad_s[2], 0.0, 1e-12);
    for (i = 0; i < 3; i++) CHECK_NEAR(ds.vel_m_s[i], i == 2 ? 0.0 : 0.0, 1e-12);
    CHECK(qa_rigid_outputs_eval(&p, &s, 0, &out) == QA_OK);
    CHECK_NEAR_N(out.torque_body_nm[0], tau, 1e-15, QA_TEST_OPS * cancel);
    CHECK_NEAR_N(out.ang_accel_body[0], tau / 5e-4, 1e-10, QA_TEST_OPS * cancel);
    /* integrated: after 0.1 s at constant torque (rotor speeds held) p = τ/Ixx t and
     * φ = ½ τ/Ixx t² (still a pure roll about body x) */
    for (k = 0; k < 100; k++)
        CHECK(qa_rigid_step_omega(&p, &s, s.omega_rad_s, 0, QA_R(1e-3), QA_RIGID_RK4) == QA_OK);
    {
        qa_real eta[3];
        CHECK(qa_quat_to_eta(s.quat, eta) == QA_OK);
        CHECK_NEAR_N(s.rates_rad_s[0], 10.0 * 0.1, 1e-10, QA_TEST_OPS * cancel);
        CHECK_NEAR(eta[2], 0.5 * 10.0 * 0.01, 1e-10);
        CHECK_NEAR(eta[1], 0.0, 1e-12);
    }
}

/* Torque-free rigid body (rotors stopped, no drag, full inertia with products of
 * inertia), tumbling from Ω0 = (3, −2, 5) rad/s for 2 s: returns the relative drift of
 * the world angular momentum L = R I Ω and of the energy E = ½ Ωᵀ I Ω. */
static int torque_free_run(qa_real dt, int method, double *dL_rel, double *dE_rel, double w_end[3])
{
    qa_rigid_params p;
    qa_rigid_state s;
    qa_real cmd[4] = {0, 0, 0, 0};
    double L[2][3], E[2], dL[3];
    int i, j, k, n = (int)(2.0 / (double)dt + 0.5), pass;
    if (qa_rigid_params_default(&p) != QA_OK) return 0;
    p.omega_min_rad_s = 0;
    for (i = 0; i < 3; i++) p.drag_lin[i] = p.drag_quad[i] = p.drag_rot[i] = 0;
    p.inertia_kgm2[0][0] = QA_R(6e-4); p.inertia_kgm2[1][1] = QA_R(7e-4); p.inertia_kgm2[2][2] = QA_R(1.1e-3);
    p.inertia_kgm2[0][1] = p.inertia_kgm2[1][0] = QA_R(2e-5);
    p.inertia_kgm2[0][2] = p.inertia_kgm2[2][0] = QA_R(-1e-5);
    p.inertia_kgm2[1][2] = p.inertia_kgm2[2][1] = QA_R(3e-5);
    if (qa_rigid_params_init(&p) != QA_OK || qa_rigid_state_init(&p, &s, 0, 0) != QA_OK) return 0;
    s.rates_rad_s[0] = 3; s.rates_rad_s[1] = -2; s.rates_rad_s[2] = 5;
    for (pass = 0; pass < 2; pass++) {
        qa_real R[9];
        double Iw[3];
        if (pass == 1)
            for (k = 0; k < n; k++)
                if (qa_rigid_step(&p, &s, cmd, 0, dt, method) != QA_OK) return 0;
        if (qa_quat_to_rotm(s.quat, R) != QA_OK) return 0;
        for (i = 0; i < 3; i++) {
            Iw[i] = 0;
            for (j = 0; j < 3; j++) Iw[i] += p.inertia_kgm2[i][j] * s.rates_rad_s[j];
        }
        for (i = 0; i < 3; i++) L[pass][i] = R[3 * i] * Iw[0] + R[3 * i + 1] * Iw[1] + R[3 * i + 2] * Iw[2];
        E[pass] = 0.5 * (s.rates_rad_s[0] * Iw[0] + s.rates_rad_s[1] * Iw[1] + s.rates_rad_s[2] * Iw[2]);
    }
    for (i = 0; i < 3; i++) dL[i] = L[1][i] - L[0][i];
    *dL_rel = norm3(dL) / norm3(L[0]);
    *dE_rel = fabs(E[1] - E[0]) / E[0];
    for (i = 0; i < 3; i++) w_end[i] = s.rates_rad_s[i];
    return 1;
}

/* in float, the 2·10⁴ steps of a neutral (not restoring) invariant each round it once:
 * n·u relative (0 in double) */
#define DRIFT_FLOAT (QA_TEST_SINGLE ? 2e4 * QA_TEST_U : 0.0)
static void test_torque_free_conservation(void)
{
    double dL, dE, dL2, dE2, w[3], w2[3];
    /* dt = 1e-4, |Ω| dt ≈ 6e-4: RK4's global error ∝ dt⁴ (measured 2.3e-8 at dt = 1e-2,
     * 2.3e-12 at 1e-3) predicts ~2e-16 here, so what remains is round-off accumulated
     * over 2e4 steps (~1e-14). 1e-12 relative is 100× that floor, and 1e4× below
     * what any first-order error (e.g. a wrong gyroscopic sign, or Euler: 6e-4) gives. */
    CHECK(torque_free_run(QA_R(1e-4), QA_RIGID_RK4, &dL, &dE, w));
    printf("torque-free RK4 at dt = 1e-4: relative drift of |L| %.3g, of E %.3g\n", dL, dE);
    CHECK(dL <= 1e-12 + DRIFT_FLOAT);
    CHECK(dE <= 1e-12 + DRIFT_FLOAT);
    /* the body did tumble (the test is not vacuous): Ω moved in body axes */
    CHECK(fabs(w[0] - 3.0) > 0.1 && fabs(w[1] + 2.0) > 0.1);
    /* order of accuracy: halving dt shrinks the RK4 drift 2⁴ = 16×, the Euler drift 2× */
    /* (in float at dt = 1e-2 the RK4 drift, 2.3e-8, is below the round-off: the order
     * is measured at dt = 0.1 and 0.05 there, where it is ~2e-4, above it) */
    CHECK(torque_free_run(QA_TEST_SINGLE ? QA_R(0.1) : QA_R(1e-2), QA_RIGID_RK4, &dL, &dE, w));
    CHECK(torque_free_run(QA_TEST_SINGLE ? QA_R(0.05) : QA_R(5e-3), QA_RIGID_RK4, &dL2, &dE2, w2));
    printf("RK4 drift ratio for dt halved: %.3g\n", dL / dL2);
    CHECK(dL / dL2 > 13.0 && dL / dL2 < 19.0);
    CHECK(torque_free_run(QA_R(1e-3), QA_RIGID_EULER, &dL, &dE, w));
    CHECK(torque_free_run(QA_R(5e-4), QA_RIGID_EULER, &dL2, &dE2, w2));
    CHECK(dE / dE2 > 1.8 && dE / dE2 < 2.2);
}

/* 10^5 steps of a spinning body: the quaternion stays unit (renormalised each step),
 * and a principal-axis spin accumulates the expected yaw angle. */
static void test_quaternion_unit_long_spin(void)
{
    qa_rigid_params p;
    qa_rigid_state s;
    qa_real cmd[4] = {0, 0, 0, 0};
    int k, method;
    CHECK(qa_rigid_params_default(&p) == QA_OK);
    p.omega_min_rad_s = 0;
    CHECK(qa_rigid_params_init(&p) == QA_OK);
    for (method = 0; method < 2; method++) {
        double maxdev = 0;
        CHECK(qa_rigid_state_init(&p, &s, 0, 0) == QA_OK);
        s.rates_rad_s[0] = QA_R(0.5); s.rates_rad_s[1] = QA_R(-0.3); s.rates_rad_s[2] = QA_R(10.0);
        for (k = 0; k < 100000; k++) {
            double d;
            if (qa_rigid_step(&p, &s, cmd, 0, QA_R(1e-3), method) != QA_OK) { CHECK(0); break; }
            d = fabs(qnorm(s.quat) - 1.0);
            if (d > maxdev) maxdev = d;
        }
        /* renormalised: four squares, a sum, a square root and a division from 1 */
        CHECK(maxdev < 1e-14 + (QA_TEST_SINGLE ? 8.0 * QA_TEST_U : 0.0));
    }
    /* pure yaw spin r = 10 rad/s for 100 s (principal axis: steady): ψ = r t mod 2π.
     * RK4 phase error per step ≈ (r dt/2)^5/120 ≈ 3e-14 → ~3e-9 over 10^5 steps. */
    CHECK(qa_rigid_state_init(&p, &s, 0, 0) == QA_OK);
    s.rates_rad_s[2] = QA_R(10.0);
    for (k = 0; k < 100000; k++)
        if (qa_rigid_step(&p, &s, cmd, 0, QA_R(1e-3), QA_RIGID_RK4) != QA_OK) { CHECK(0); break; }
    {
        qa_real eta[3];
        CHECK(qa_quat_to_eta(s.quat, eta) == QA_OK);
        /* in float each of the 10^5 steps rounds the phase once: n = 10^5 */
        CHECK_NEAR_N(eta[0], qa_wrap_pi(QA_R(1000.0)), 1e-7, 1e5);
        CHECK_NEAR(eta[1], 0.0, 1e-12);
        CHECK_NEAR(eta[2], 0.0, 1e-12);
        CHECK_NEAR(s.rates_rad_s[2], 10.0, 1e-12);
    }
}

/* Motor lag: a 0 → 1 command step reaches 1 − e^{−1} = 63.2 % of the range at t = τ,
 * for either method (the lag is integrated exactly), and never overshoots. */
static void test_motor_lag(void)
{
    qa_rigid_params p;
    qa_rigid_state s;
    qa_real cmd[4] = {QA_R(1.0), QA_R(1.0), QA_R(1.0), QA_R(1.0)};
    int k, method, i;
    CHECK(qa_rigid_params_default(&p) == QA_OK);
    for (method = 0; method < 2; method++) {
        double frac;
        CHECK(qa_rigid_state_init(&p, &s, 0, 0) == QA_OK);
        for (k = 0; k < 20; k++)
            CHECK(qa_rigid_step(&p, &s, cmd, 0, p.motor_tau_s / 20, method) == QA_OK);
        for (i = 0; i < 4; i++) {
            frac = (s.omega_rad_s[i] - p.omega_min_rad_s) / (p.omega_max_rad_s - p.omega_min_rad_s);
            CHECK_NEAR(frac, 1.0 - exp(-1.0), 1e-12);
        }
    }
    /* a huge step (dt = 10 τ) lands at ω_max without overshoot */
    CHECK(qa_rigid_state_init(&p, &s, 0, 0) == QA_OK);
    CHECK(qa_rigid_step(&p, &s, cmd, 0, 10 * p.motor_tau_s, QA_RIGID_EULER) == QA_OK);
    for (i = 0; i < 4; i++) CHECK(s.omega_rad_s[i] <= p.omega_max_rad_s);
    CHECK_NEAR(s.omega_rad_s[0], p.omega_max_rad_s - (p.omega_max_rad_s - p.omega_min_rad_s) * exp(-10.0), 1e-9);
    /* derivative reports τ ω̇ = ω_cmd − ω */
    {
        qa_rigid_state ds;
        qa_real omc[4] = {QA_R(3000.0), QA_R(3000.0), QA_R(9999.0), QA_R(0.0)};
        CHECK(qa_rigid_state_init(&p, &s, 0, 0) == QA_OK);
        CHECK(qa_rigid_derivative(&p, &s, omc, 0, &ds) == QA_OK);
        CHECK_NEAR(ds.omega_rad_s[0], (3000.0 - 450.0) / 0.02, 1e-9);
        CHECK_NEAR(ds.omega_rad_s[2], (4500.0 - 450.0) / 0.02, 1e-9); /* clamped to ω_max */
        CHECK_NEAR(ds.omega_rad_s[3], 0.0, 1e-12);                    /* clamped to ω_min */
    }
    /* command mapping: clamp and non-finite → 0 */
    {
        qa_real c[4] = {QA_R(-1.0), QA_R(2.0), QA_R(0.5), QA_R(0.0)}, om[4];
        c[3] = (qa_real)NAN;
        CHECK(qa_rigid_cmd_to_omega(&p, c, om) == QA_OK);
        CHECK_NEAR(om[0], 450.0, 1e-12);
        CHECK_NEAR(om[1], 4500.0, 1e-12);
        CHECK_NEAR(om[2], 2475.0, 1e-12);
        CHECK_NEAR(om[3], 450.0, 1e-12);
    }
}

/* Drag: motors off (ω = 0), falling in a steady horizontal wind. Terminal state:
 * horizontal velocity = wind (no relative air speed sideways), vertical speed solves
 * m g = D_lin,z v + D_quad,z v² (‖v_rel‖ = v). */
static void test_drag_terminal_velocity(void)
{
    qa_rigid_params p;
    qa_rigid_state s;
    qa_rigid_outputs out;
    qa_real cmd[4] = {0, 0, 0, 0};
    qa_real wind[3] = {QA_R(3.0), QA_R(-1.0), QA_R(0.0)};
    double dl, dq, vt, m;
    int k;
    CHECK(qa_rigid_params_default(&p) == QA_OK);
    p.omega_min_rad_s = 0;
    CHECK(qa_rigid_params_init(&p) == QA_OK);
    CHECK(qa_rigid_state_init(&p, &s, 0, 0) == QA_OK);
    s.omega_rad_s[0] = s.omega_rad_s[1] = s.omega_rad_s[2] = s.omega_rad_s[3] = 0;
    for (k = 0; k < 6000; k++) /* 60 s; slowest time constant ≈ 3.4 s */
        if (qa_rigid_step(&p, &s, cmd, wind, QA_R(1e-2), QA_RIGID_RK4) != QA_OK) { CHECK(0); break; }
    m = p.mass_kg; dl = p.drag_lin[2]; dq = p.drag_quad[2];
    vt = (-dl + sqrt(dl * dl + 4.0 * dq * m * 9.81)) / (2.0 * dq);
    /* at a stable equilibrium each step's rounding (u |v|) is undone at the rate dt/τ:
     * the float error settles at u |v| τ/dt, n = τ/dt = 3.4 s / 10 ms steps */
    CHECK_NEAR_N(s.vel_m_s[0], 3.0, 1e-6, 3.4 / 1e-2);
    CHECK_NEAR_N(s.vel_m_s[1], -1.0, 1e-6, 3.4 / 1e-2);
    CHECK_NEAR_N(s.vel_m_s[2], -vt, 1e-6, 3.4 / 1e-2);
    CHECK(vt > 15.0 && vt < 20.0); /* ≈ 17.2 m/s with the defaults */
    /* falling at terminal speed, the accelerometer reads the drag: m g / m = g up */
    CHECK(qa_rigid_outputs_eval(&p, &s, wind, &out) == QA_OK);
    /* inherits the velocity's error times ∂(drag/m)/∂v · v/g ≈ 2 */
    CHECK_NEAR_N(out.specific_force_body[2], 9.81, 1e-5, 2.0 * 3.4 / 1e-2);
    CHECK_NEAR(out.thrust_n, 0.0, 1e-15);
    /* hovering in wind at rest: drag = −(D_lin + D_quad |w|) (0 − w) along +x */
    CHECK(qa_rigid_state_hover(&p, &s, 0, 0) == QA_OK);
    {
        qa_real wx[3] = {QA_R(4.5), QA_R(0.0), QA_R(0.0)};
        CHECK(qa_rigid_outputs_eval(&p, &s, wx, &out) == QA_OK);
        CHECK_NEAR(out.drag_force_body_n[0], 0.03 * 4.5 + 0.006 * 4.5 * 4.5, 1e-12);
        CHECK_NEAR(out.accel_world[0], (0.03 * 4.5 + 0.006 * 4.5 * 4.5) / 0.45, 1e-12);
    }
}

/* Non-finite or absurd inputs never produce a NaN state; bad parameters are rejected. */
static void test_robustness(void)
{
    qa_rigid_params p, bad;
    qa_rigid_state s, before;
    qa_real cmd[4] = {QA_R(0.5), QA_R(0.5), QA_R(0.5), QA_R(0.5)};
    qa_real wind[3] = {QA_R(1.0), QA_R(0.0), QA_R(0.0)};
    int k, i;
    CHECK(qa_rigid_params_default(&p) == QA_OK);
    CHECK(qa_rigid_state_hover(&p, &s, 0, 0) == QA_OK);
    cmd[0] = (qa_real)NAN; cmd[1] = (qa_real)INFINITY; cmd[2] = (qa_real)-INFINITY;
    wind[0] = (qa_real)NAN; wind[1] = (qa_real)INFINITY;
    for (k = 0; k < 200; k++) {
        CHECK(qa_rigid_step(&p, &s, cmd, wind, QA_R(5e-3), k % 2) == QA_OK);
    }
    CHECK(qa_isfinite(s.pos_m[0]) && qa_isfinite(s.pos_m[1]) && qa_isfinite(s.pos_m[2]));
    CHECK(qa_isfinite(s.quat[0]) && qa_isfinite(s.rates_rad_s[0]) && qa_isfinite(s.rates_rad_s[1]));
    for (i = 0; i < 4; i++) CHECK(qa_isfinite(s.omega_rad_s[i]));
    /* non-finite commands (NaN, ±inf) mean 0: those rotors spin down to idle */
    for (i = 0; i < 3; i++) CHECK_NEAR(s.omega_rad_s[i], p.omega_min_rad_s, 1e-6);

    /* bad dt / method / huge wind: error, state untouched */
    before = s;
    CHECK(qa_rigid_step(&p, &s, cmd, 0, (qa_real)NAN, QA_RIGID_RK4) == QA_ERR_DT);
    CHECK(qa_rigid_step(&p, &s, cmd, 0, QA_R(0.0), QA_RIGID_RK4) == QA_ERR_DT);
    CHECK(qa_rigid_step(&p, &s, cmd, 0, QA_R(-1e-3), QA_RIGID_RK4) == QA_ERR_DT);
    CHECK(qa_rigid_step(&p, &s, cmd, 0, QA_R(1e-3), 7) == QA_ERR_METHOD);
    wind[0] = QA_R(1e30); wind[1] = 0;   /* finite in float and double; its drag is not */
    CHECK(qa_rigid_step(&p, &s, cmd, wind, QA_R(1e-3), QA_RIGID_RK4) == QA_ERR_DIVERGED);
    CHECK(qa_rigid_step(&p, &s, 0, 0, QA_R(1e-3), QA_RIGID_RK4) == QA_ERR_NULL);
    CHECK(s.pos_m[0] == before.pos_m[0] && s.vel_m_s[0] == before.vel_m_s[0] &&
          s.quat[0] == before.quat[0] && s.omega_rad_s[0] == before.omega_rad_s[0]);
    /* a NaN already in the state is refused, not propagated */
    s.vel_m_s[1] = (qa_real)NAN;
    CHECK(qa_rigid_step(&p, &s, cmd, 0, QA_R(1e-3), QA_RIGID_RK4) == QA_ERR_NONFINITE);
    s = before;
    s.quat[0] = s.quat[1] = s.quat[2] = s.quat[3] = 0;
    CHECK(qa_rigid_step(&p, &s, cmd, 0, QA_R(1e-3), QA_RIGID_RK4) == QA_ERR_PARAM);

    /* parameters */
    bad = p; bad.mass_kg = (qa_real)NAN;
    CHECK(qa_rigid_params_init(&bad) == QA_ERR_NONFINITE);
    CHECK(bad.initialized == 0);
    CHECK(qa_rigid_step(&bad, &s, cmd, 0, QA_R(1e-3), QA_RIGID_RK4) == QA_ERR_PARAM);
    bad = p; bad.mass_kg = 0;
    CHECK(qa_rigid_params_init(&bad) == QA_ERR_PARAM);
    bad = p; bad.inertia_kgm2[1][1] = QA_R(-6e-4);
    CHECK(qa_rigid_params_init(&bad) == QA_ERR_PARAM);
    bad = p; bad.inertia_kgm2[0][1] = bad.inertia_kgm2[1][0] = QA_R(6e-4); /* det < 0 */
    CHECK(qa_rigid_params_init(&bad) == QA_ERR_PARAM);
    bad = p; bad.inertia_kgm2[0][1] = QA_R(1e-4); /* not symmetric */
    CHECK(qa_rigid_params_init(&bad) == QA_ERR_PARAM);
    bad = p; bad.inertia_kgm2[2][2] = (qa_real)INFINITY;
    CHECK(qa_rigid_params_init(&bad) == QA_ERR_NONFINITE);
    bad = p; bad.omega_max_rad_s = bad.omega_min_rad_s;
    CHECK(qa_rigid_params_init(&bad) == QA_ERR_PARAM);
    bad = p; bad.spin_dir[0] = QA_SPIN_CCW; bad.spin_dir[3] = QA_SPIN_CCW; /* all alike: no yaw */
    bad.spin_dir[1] = QA_SPIN_CCW; bad.spin_dir[2] = QA_SPIN_CCW;
    CHECK(qa_rigid_params_init(&bad) == QA_ERR_PARAM);
    bad = p; bad.frame = 5;
    CHECK(qa_rigid_params_init(&bad) == QA_ERR_PARAM);
    bad = p; bad.drag_quad[0] = QA_R(-0.1);
    CHECK(qa_rigid_params_init(&bad) == QA_ERR_PARAM);
    bad = p; bad.motor_tau_s = QA_R(-0.01);
    CHECK(qa_rigid_params_init(&bad) == QA_ERR_PARAM);
    CHECK(qa_rigid_params_init(0) == QA_ERR_NULL);

    /* instantaneous motors (τ = 0) are allowed: ω jumps to the command */
    bad = p; bad.motor_tau_s = 0;
    CHECK(qa_rigid_params_init(&bad) == QA_OK);
    CHECK(qa_rigid_state_init(&bad, &s, 0, 0) == QA_OK);
    cmd[0] = cmd[1] = cmd[2] = cmd[3] = QA_R(1.0);
    CHECK(qa_rigid_step(&bad, &s, cmd, 0, QA_R(1e-3), QA_RIGID_RK4) == QA_OK);
    CHECK_NEAR(s.omega_rad_s[2], bad.omega_max_rad_s, 1e-12);
}

/* The ground plane: clamps and stops a body below it, levels it on request (yaw kept),
 * and lets a body resting on it lift off. */
static void test_ground_contact(void)
{
    qa_rigid_state s;
    qa_real eta[3] = {QA_R(0.7), QA_R(0.2), QA_R(-0.1)}, out[3];
    int i;
    for (i = 0; i < 3; i++) { s.pos_m[i] = 0; s.vel_m_s[i] = 0; s.rates_rad_s[i] = QA_R(1.0); }
    s.pos_m[2] = QA_R(-0.01);
    s.vel_m_s[2] = QA_R(-2.0);
    s.vel_m_s[0] = QA_R(0.5);
    CHECK(qa_eta_to_quat(eta, s.quat) == QA_OK);
    CHECK(qa_rigid_ground_contact(&s, QA_R(0.0), 0) == 1);
    CHECK(s.pos_m[2] == 0 && s.vel_m_s[2] == 0 && s.vel_m_s[0] == 0);
    CHECK(s.rates_rad_s[0] == QA_R(1.0)); /* level = 0: attitude and rates untouched */
    s.pos_m[2] = QA_R(-0.01);
    CHECK(qa_rigid_ground_contact(&s, QA_R(0.0), 1) == 1);
    CHECK(qa_quat_to_eta(s.quat, out) == QA_OK);
    CHECK_NEAR(out[0], 0.7, 1e-12);
    CHECK_NEAR(out[1], 0.0, 1e-12);
    CHECK_NEAR(out[2], 0.0, 1e-12);
    CHECK(s.rates_rad_s[0] == 0 && s.rates_rad_s[2] == 0);
    s.vel_m_s[2] = QA_R(0.3); /* on the plane and rising: lift-off, not contact */
    CHECK(qa_rigid_ground_contact(&s, QA_R(0.0), 1) == 0);
    CHECK(s.vel_m_s[2] == QA_R(0.3));
    s.pos_m[2] = QA_R(0.5);
    CHECK(qa_rigid_ground_contact(&s, QA_R(0.0), 1) == 0);
    CHECK(qa_rigid_ground_contact(NULL, QA_R(0.0), 1) == 0);
}

int main(void)
{
    test_ground_contact();
    test_defaults();
    test_mixer_signs();
    test_allocation_round_trip();
    test_attitude_conversions();
    test_pitch_accelerates_plus_x();
    test_hover_trim();
    test_roll_torque();
    test_torque_free_conservation();
    test_quaternion_unit_long_spin();
    test_motor_lag();
    test_drag_terminal_velocity();
    test_robustness();
    TEST_MAIN_END();
}
