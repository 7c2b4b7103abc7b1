/* Tests of the paper plant (plant.c), eqs. (1)–(4) with the §1 gyroscopic terms and the
 * §7 disturbance primitives: hover equilibrium, free fall, the thrust direction against a
 * rotation matrix built here, the gyroscopic terms against Euler's rigid-body equations
 * and their conservation laws, and the order of accuracy of Euler and RK4 on a solution
 * known in closed form. */
#include <string.h>
#include "quadadrc/plant.h"
#include "qa_test.h"

static qa_paper_plant plant(double mass)
{
    qa_paper_plant p;
    memset(&p, 0, sizeof p);
    p.mass_kg = (qa_real)mass;
    p.ixx = QA_R(0.0142); p.iyy = QA_R(0.0142); p.izz = QA_R(0.0071);
    p.g = QA_G;
    p.gyroscopic = 0;
    return p;
}

static void zero_state(qa_real s[QA_STATE_N])
{
    int i;
    for (i = 0; i < QA_STATE_N; i++) s[i] = 0;
}

static void test_check(void)
{
    qa_paper_plant p = plant(0.45);
    CHECK(qa_paper_plant_check(&p) == QA_OK);
    CHECK(qa_paper_plant_check(NULL) == QA_ERR_NULL);
    p.mass_kg = 0; CHECK(qa_paper_plant_check(&p) == QA_ERR_PARAM); p = plant(0.45);
    p.izz = QA_R(-1.0); CHECK(qa_paper_plant_check(&p) == QA_ERR_PARAM); p = plant(0.45);
    p.g = QA_R(-9.81); CHECK(qa_paper_plant_check(&p) == QA_ERR_PARAM); p = plant(0.45);
    p.ixx = (qa_real)NAN; CHECK(qa_paper_plant_check(&p) == QA_ERR_NONFINITE); p = plant(0.45);
    p.dist[QA_CH_PHI].phase[1] = (qa_real)INFINITY; CHECK(qa_paper_plant_check(&p) == QA_ERR_NONFINITE); p = plant(0.45);
    p.dist[QA_CH_Y].drag = (qa_real)NAN; CHECK(qa_paper_plant_check(&p) == QA_ERR_NONFINITE);
    /* g = 0 (a plant in space) is allowed */
    p = plant(0.45); p.g = 0; CHECK(qa_paper_plant_check(&p) == QA_OK);
}

/* d(t, v) = constant + slope t − drag v + Σ amp_i sin(freq_i t + phase_i) */
static void test_disturbance_closed_form(void)
{
    qa_disturbance d;
    const double t = 1.7, v = -0.4;
    memset(&d, 0, sizeof d);
    d.constant = QA_R(0.3); d.slope = QA_R(-0.05); d.drag = QA_R(0.1);
    d.amp[0] = QA_R(0.2); d.freq[0] = QA_R(0.5); d.phase[0] = QA_R(0.0);
    d.amp[1] = QA_R(-0.7); d.freq[1] = QA_R(3.0); d.phase[1] = QA_R(1.1);
    CHECK_NEAR(qa_disturbance_eval(&d, (qa_real)t, (qa_real)v),
               0.3 - 0.05 * t + 0.1 * 0.4 + 0.2 * sin(0.5 * t) - 0.7 * sin(3.0 * t + 1.1), 1e-14);
}

/* ξ per channel equals qa_disturbance_eval with the channel's own rate, ξz includes −g;
 * channels sharing a frequency but not a phase (or sharing both with other amplitudes)
 * keep their own values (the shared-sine cache must not mix them). */
static void test_xi_channels(void)
{
    qa_paper_plant p = plant(0.45);
    qa_real s[QA_STATE_N], xi[QA_CH_N];
    const double t = 2.3;
    int c;
    zero_state(s);
    for (c = 0; c < QA_CH_N; c++) {
        p.dist[c].constant = (qa_real)(0.01 * c);
        p.dist[c].drag = (qa_real)(0.1 + 0.05 * c);
        p.dist[c].amp[0] = (qa_real)(0.1 * (c + 1));
        p.dist[c].freq[0] = QA_R(1.0);                       /* the same ω everywhere */
        p.dist[c].phase[0] = (qa_real)(c % 2 ? 0.5 : 0.0);   /* two phases */
        p.dist[c].amp[1] = c == 2 ? QA_R(0.3) : QA_R(0.0);
        p.dist[c].freq[1] = QA_R(0.5);
        s[QA_S_VX + c] = (qa_real)(0.2 * c - 0.5);
    }
    qa_paper_plant_xi(&p, (qa_real)t, s, xi);
    for (c = 0; c < QA_CH_N; c++) {
        double expect = 0.01 * c - (0.1 + 0.05 * c) * (0.2 * c - 0.5) + 0.1 * (c + 1) * sin(t + (c % 2 ? 0.5 : 0.0))
                        + (c == 2 ? 0.3 * sin(0.5 * t) - 9.81 : 0.0);
        CHECK_NEAR(xi[c], expect, 1e-14);
        if (c != QA_CH_Z)
            CHECK_NEAR(xi[c], qa_disturbance_eval(&p.dist[c], (qa_real)t, s[QA_S_VX + c]), 1e-15);
    }
}

/* Hover: F = m g, τ = 0, no disturbance, at rest at any position and heading: ṡ = 0
 * exactly (m = 0.5 makes F/m exact in both precisions), and 10 s of either integrator
 * leave the state bit-identical. With m = 0.45, F/m = g to one rounding. */
static void test_hover_equilibrium(void)
{
    qa_paper_plant p = plant(0.5);
    qa_real s[QA_STATE_N], s0[QA_STATE_N], ds[QA_STATE_N], tau[3] = {0, 0, 0};
    qa_real f = p.mass_kg * p.g;
    int i, k, integ;
    zero_state(s);
    s[QA_S_X] = QA_R(1.5); s[QA_S_Y] = QA_R(-2.0); s[QA_S_Z] = QA_R(1.0); s[QA_S_PSI] = QA_R(2.1);
    memcpy(s0, s, sizeof s);
    qa_paper_plant_deriv(&p, QA_R(0.0), s, f, tau, ds);
    for (i = 0; i < QA_STATE_N; i++) CHECK(ds[i] == 0);
    for (integ = 0; integ < 2; integ++) {
        memcpy(s, s0, sizeof s);
        for (k = 0; k < 10000; k++) qa_paper_plant_step(&p, (qa_real)(k * 1e-3), s, f, tau, QA_R(1e-3), integ);
        for (i = 0; i < QA_STATE_N; i++) CHECK(s[i] == s0[i]);
    }
    p = plant(0.45);
    qa_paper_plant_deriv(&p, QA_R(0.0), s0, p.mass_kg * p.g, tau, ds);
    CHECK_NEAR(ds[QA_S_VZ], 0.0, 1e-14);
    /* a thrust 10 % above hover accelerates upward at 0.1 g */
    qa_paper_plant_deriv(&p, QA_R(0.0), s0, QA_R(1.1) * p.mass_kg * p.g, tau, ds);
    CHECK_NEAR(ds[QA_S_VZ], 0.981, 1e-14);
}

/* Free fall: F = 0 → z̈ = −g. RK4 integrates the quadratic exactly; Euler's position
 * lags by g dt t/2 (z_n = z0 − g dt² n(n − 1)/2), its velocity is exact. */
static void test_free_fall(void)
{
    qa_paper_plant p = plant(0.45);
    qa_real s[QA_STATE_N], tau[3] = {0, 0, 0};
    const double dt = 1e-3;
    const int n = 1000;
    int k, integ;
    for (integ = 0; integ < 2; integ++) {
        double t = n * dt;
        zero_state(s);
        s[QA_S_Z] = QA_R(10.0);
        s[QA_S_VX] = QA_R(1.0);      /* a horizontal velocity is kept (no drag) */
        for (k = 0; k < n; k++) qa_paper_plant_step(&p, (qa_real)(k * dt), s, QA_R(0.0), tau, (qa_real)dt, integ);
        CHECK_NEAR_N(s[QA_S_VZ], -9.81 * t, 1e-12, 2 * n);
        CHECK_NEAR_N(s[QA_S_X], 1.0 * t, 1e-12, 2 * n);
        if (integ == QA_INT_RK4)
            CHECK_NEAR_N(s[QA_S_Z], 10.0 - 0.5 * 9.81 * t * t, 1e-11, 4 * n);
        else
            CHECK_NEAR_N(s[QA_S_Z], 10.0 - 9.81 * dt * dt * n * (n - 1) / 2.0, 1e-11, 4 * n);
        CHECK_NEAR(s[QA_S_VY] + s[QA_S_PSI] + s[QA_S_THETA] + s[QA_S_PHI], 0.0, 0.0);
    }
}

/* (1)–(3): the thrust acceleration is (F/m) R(ψ, θ, φ) e3 with R = Rz(ψ) Ry(θ) Rx(φ)
 * (ZYX, z up), built here as a matrix product; its norm is F/m at any attitude.
 * Sign conventions: θ > 0 (ψ = 0) accelerates +x, φ > 0 accelerates −y. τ enters (4) as
 * (ψ̈, θ̈, φ̈) = τ. */
static void test_thrust_direction(void)
{
    qa_paper_plant p = plant(0.45);
    qa_real s[QA_STATE_N], ds[QA_STATE_N], tau[3] = {QA_R(0.7), QA_R(-1.3), QA_R(2.9)};
    static const double angles[][3] = {{0.0, 0.2, 0.0}, {0.0, 0.0, 0.2}, {1.0, 0.3, -0.4}, {-2.5, -0.6, 0.9}, {3.0, 1.2, 1.4}};
    const double f = 6.0;
    int a, i, j, l;
    for (a = 0; a < 5; a++) {
        double psi = angles[a][0], th = angles[a][1], ph = angles[a][2];
        double rz[3][3] = {{cos(psi), -sin(psi), 0}, {sin(psi), cos(psi), 0}, {0, 0, 1}};
        double ry[3][3] = {{cos(th), 0, sin(th)}, {0, 1, 0}, {-sin(th), 0, cos(th)}};
        double rx[3][3] = {{1, 0, 0}, {0, cos(ph), -sin(ph)}, {0, sin(ph), cos(ph)}};
        double rzy[3][3], r[3][3], norm = 0;
        for (i = 0; i < 3; i++)
            for (j = 0; j < 3; j++) {
                rzy[i][j] = 0;
                for (l = 0; l < 3; l++) rzy[i][j] += rz[i][l] * ry[l][j];
            }
        for (i = 0; i < 3; i++)
            for (j = 0; j < 3; j++) {
                r[i][j] = 0;
                for (l = 0; l < 3; l++) r[i][j] += rzy[i][l] * rx[l][j];
            }
        zero_state(s);
        s[QA_S_PSI] = (qa_real)psi; s[QA_S_THETA] = (qa_real)th; s[QA_S_PHI] = (qa_real)ph;
        p.g = 0;
        qa_paper_plant_deriv(&p, QA_R(0.0), s, (qa_real)f, tau, ds);
        for (i = 0; i < 3; i++) {
            CHECK_NEAR(ds[QA_S_VX + i], f / 0.45 * r[i][2], 1e-13);
            norm += (double)ds[QA_S_VX + i] * (double)ds[QA_S_VX + i];
            CHECK(ds[QA_S_DPSI + i] == tau[i]);
        }
        CHECK_NEAR(sqrt(norm), f / 0.45, 1e-13);
        if (a == 0) CHECK(ds[QA_S_VX] > 0 && ds[QA_S_VY] == 0);
        if (a == 1) CHECK(ds[QA_S_VY] < 0 && ds[QA_S_VX] == 0);
    }
}

/* §1 gyroscopic terms equal Euler's equations with (p, q, r) ≈ (φ̇, θ̇, ψ̇):
 * Ixx ṗ = (Iyy − Izz) q r,  Iyy q̇ = (Izz − Ixx) r p,  Izz ṙ = (Ixx − Iyy) p q,
 * checked by value on an asymmetric body; then, torque-free, the rotational energy
 * ½ Σ I ω² and the squared momentum Σ (I ω)² are invariants of these terms (RK4 keeps them
 * to O(dt⁴)), and the paper's Ixx = Iyy body keeps ψ̇ constant. */
static void test_gyroscopic(void)
{
    qa_paper_plant p = plant(0.45);
    qa_real s[QA_STATE_N], xi[QA_CH_N], tau[3] = {0, 0, 0};
    const double ixx = 0.02, iyy = 0.01, izz = 0.03, r0 = 2.0, q0 = 3.0, p0 = 5.0;
    double e0, h0, e1, h1;
    int k;
    p.ixx = (qa_real)ixx; p.iyy = (qa_real)iyy; p.izz = (qa_real)izz;
    p.gyroscopic = 1;
    zero_state(s);
    s[QA_S_DPSI] = (qa_real)r0; s[QA_S_DTHETA] = (qa_real)q0; s[QA_S_DPHI] = (qa_real)p0;
    qa_paper_plant_xi(&p, QA_R(0.0), s, xi);
    CHECK_NEAR(xi[QA_CH_PSI], (ixx - iyy) * p0 * q0 / izz, 1e-13);    /* +5 */
    CHECK_NEAR(xi[QA_CH_THETA], (izz - ixx) * r0 * p0 / iyy, 1e-13);  /* +10 */
    CHECK_NEAR(xi[QA_CH_PHI], (iyy - izz) * q0 * r0 / ixx, 1e-13);    /* −6 */
    CHECK(xi[QA_CH_PSI] > 0 && xi[QA_CH_THETA] > 0 && xi[QA_CH_PHI] < 0);
    p.gyroscopic = 0;
    qa_paper_plant_xi(&p, QA_R(0.0), s, xi);
    CHECK(xi[QA_CH_PSI] == 0 && xi[QA_CH_THETA] == 0 && xi[QA_CH_PHI] == 0);
    /* invariants over 1 s of RK4 at 1 ms (F = 0 and g = 0: only the attitude moves) */
    p.gyroscopic = 1;
    p.g = 0;
    e0 = 0.5 * (ixx * p0 * p0 + iyy * q0 * q0 + izz * r0 * r0);
    h0 = ixx * ixx * p0 * p0 + iyy * iyy * q0 * q0 + izz * izz * r0 * r0;
    for (k = 0; k < 1000; k++) qa_paper_plant_step(&p, (qa_real)(k * 1e-3), s, QA_R(0.0), tau, QA_R(1e-3), QA_INT_RK4);
    {
        double pr = s[QA_S_DPHI], qr = s[QA_S_DTHETA], rr = s[QA_S_DPSI];
        e1 = 0.5 * (ixx * pr * pr + iyy * qr * qr + izz * rr * rr);
        h1 = ixx * ixx * pr * pr + iyy * iyy * qr * qr + izz * izz * rr * rr;
    }
    printf("gyroscopic RK4 1 s: energy %.12g -> %.12g, |H|^2 %.12g -> %.12g, rates moved to (%.3f %.3f %.3f)\n",
           e0, e1, h0, h1, (double)s[QA_S_DPSI], (double)s[QA_S_DTHETA], (double)s[QA_S_DPHI]);
    CHECK(fabs((double)s[QA_S_DPHI] - p0) > 0.1);            /* the terms really act */
    CHECK_NEAR_N(e1 / e0, 1.0, 1e-8, 1000 * 8);
    CHECK_NEAR_N(h1 / h0, 1.0, 1e-8, 1000 * 8);
    /* Ixx = Iyy: ψ̇ is an invariant (ξψ = 0) */
    p = plant(0.45);
    p.gyroscopic = 1;
    p.g = 0;
    zero_state(s);
    s[QA_S_DPSI] = QA_R(2.0); s[QA_S_DTHETA] = QA_R(3.0); s[QA_S_DPHI] = QA_R(5.0);
    for (k = 0; k < 1000; k++) qa_paper_plant_step(&p, (qa_real)(k * 1e-3), s, QA_R(0.0), tau, QA_R(1e-3), QA_INT_RK4);
    CHECK(s[QA_S_DPSI] == QA_R(2.0));
    /* and θ̇² + φ̇² is kept (the pair rotates at (Izz − Ixx)/Ixx · ψ̇ = −ψ̇/2) */
    CHECK_NEAR_N((double)s[QA_S_DTHETA] * s[QA_S_DTHETA] + (double)s[QA_S_DPHI] * s[QA_S_DPHI], 34.0, 1e-8, 1000 * 8);
}

/* Known solution: with F = 0, ẍ = −c ẋ + A sin ωt (x channel's drag and sine), so
 *   v(t) = C e^(−ct) + A (c sin ωt − ω cos ωt)/(c² + ω²),  C = v0 + A ω/(c² + ω²),
 *   x(t) = x0 + C (1 − e^(−ct))/c + A/(c² + ω²) [c (1 − cos ωt)/ω − sin ωt].
 * The global error at t = 4 s must scale as dt for Euler and dt⁴ for RK4 (the sine is
 * evaluated at t + dt/2 and t + dt inside the step, which the order needs). */
static double known_error(int integ, double dt)
{
    qa_paper_plant p = plant(0.45);
    qa_real s[QA_STATE_N], tau[3] = {0, 0, 0};
    const double c = 0.5, A = 1.0, w = 2.0, v0 = 1.0, T = 4.0;
    double C = v0 + A * w / (c * c + w * w), xe, ve;
    int k, n = (int)(T / dt + 0.5);
    p.dist[QA_CH_X].drag = (qa_real)c;
    p.dist[QA_CH_X].amp[0] = (qa_real)A;
    p.dist[QA_CH_X].freq[0] = (qa_real)w;
    zero_state(s);
    s[QA_S_VX] = (qa_real)v0;
    for (k = 0; k < n; k++) qa_paper_plant_step(&p, (qa_real)(k * dt), s, QA_R(0.0), tau, (qa_real)dt, integ);
    ve = C * exp(-c * T) + A * (c * sin(w * T) - w * cos(w * T)) / (c * c + w * w);
    xe = C * (1 - exp(-c * T)) / c + A / (c * c + w * w) * (c * (1 - cos(w * T)) / w - sin(w * T));
    return fmax(fabs((double)s[QA_S_X] - xe), fabs((double)s[QA_S_VX] - ve));
}

static void test_order_of_accuracy(void)
{
    /* step sizes where the leading term dominates: ω dt ≤ 0.2 for Euler, ≤ 0.8 for RK4 */
    double e_eu[3], e_rk[3];
    int i;
    for (i = 0; i < 3; i++) {
        double dt = 0.1 / (1 << i);
        e_eu[i] = known_error(QA_INT_EULER, dt / 10.0);
        e_rk[i] = known_error(QA_INT_RK4, 4.0 * dt);
        printf("known solution: Euler dt %.4f err %.3g; RK4 dt %.4f err %.3g\n", dt / 10.0, e_eu[i], 4.0 * dt, e_rk[i]);
    }
    for (i = 0; i < 2; i++) {
        /* the rounding floor of the RK4 run: one rounding of x (|x| ≈ 2) per step */
        double steps = 4.0 / (0.4 / (1 << (i + 1))), floor_rk = qa_test_tol(0.0, steps, 2.0);
        CHECK_NEAR(e_eu[i] / e_eu[i + 1], 2.0, 0.1);
        /* in single precision the 0.1 s run (7e-7) sits at that floor: a ratio is
         * checked only where the finer error is 4 floors above it (the 0.4 → 0.2 pair) */
        if (e_rk[i + 1] > 4.0 * floor_rk) CHECK_NEAR(e_rk[i] / e_rk[i + 1], 16.0, 2.0);
        else CHECK(QA_TEST_SINGLE);
    }
    CHECK(e_rk[0] < 1e-3 && e_eu[2] < 1e-2);
}

int main(void)
{
    test_check();
    test_disturbance_closed_form();
    test_xi_channels();
    test_hover_equilibrium();
    test_free_fall();
    test_thrust_direction();
    test_gyroscopic();
    test_order_of_accuracy();
    TEST_MAIN_END();
}
