/* Tests of the control laws (control.c): the direct z law (12) with its tilt guard and
 * thrust saturation, the angle references (24)–(25) against the plant's (1)–(2), the x–y
 * law (23), the attitude law (32), continuous twisting (§5), Levant's differentiator and
 * the PID. Oracles are closed forms written from EQUATIONS.md, not from the code. */
#include "quadadrc/control.h"
#include "qa_test.h"

#define MASS 0.45

static qa_adrc_z_params z_params(void)
{
    qa_adrc_z_params p;
    p.mass_kg = QA_R(0.45);
    p.k0z = QA_R(9.0);
    p.k1z = QA_R(6.0);
    p.thrust_min_n = QA_R(0.0);
    p.thrust_max_n = QA_R(12.0);
    p.tilt_cos_min = QA_R(0.5);
    return p;
}

static qa_adrc_xy_params xy_params(void)
{
    qa_adrc_xy_params p;
    p.k0[0] = QA_R(2.25); p.k0[1] = QA_R(4.0);
    p.k1[0] = QA_R(3.0); p.k1[1] = QA_R(4.0);
    p.angle_max_rad = QA_R(0.6);
    p.u_z_min = QA_R(1.0);
    return p;
}

/* Given: hover at the reference with exact estimates (ẑ2 = 0, ẑ3 = −g), level.
 * Then: u_z = g and F = m g exactly (eq. (12) has nothing to round but m·g). */
static void test_z_hover_is_mg(void)
{
    qa_adrc_z_params p = z_params();
    qa_real ref[3] = {QA_R(1.0), QA_R(0.0), QA_R(0.0)};
    qa_adrc_z_out o;
    CHECK(qa_adrc_z_check(&p) == QA_OK);
    qa_adrc_z(&p, ref, QA_R(1.0), QA_R(0.0), -QA_G, QA_R(0.0), QA_R(0.0), &o);
    CHECK(o.u_z == QA_G);
    CHECK(o.thrust_n == p.mass_kg * QA_G);
    CHECK(o.saturated == 0);
    CHECK_NEAR(o.u_z_applied, 9.81, 1e-14);
    /* ẑ3 non-finite: the law falls back to −g, so hover is still m g */
    qa_adrc_z(&p, ref, QA_R(1.0), QA_R(0.0), (qa_real)NAN, QA_R(0.0), QA_R(0.0), &o);
    CHECK(o.thrust_n == p.mass_kg * QA_G);
}

/* eq. (12) term by term: u_z = z̈* − k1z (ẑ2 − ż*) − k0z (z − z*) − ẑ3,
 * F = m u_z / (cθ cφ), and the observer input (cθcφ/m) F = u_z when not saturated. */
static void test_z_law_closed_form(void)
{
    qa_adrc_z_params p = z_params();
    qa_real ref[3] = {QA_R(1.0), QA_R(0.2), QA_R(0.5)};
    qa_adrc_z_out o;
    const double th = 0.3, ph = -0.2;
    double u = 0.5 - 6.0 * (0.1 - 0.2) - 9.0 * (0.9 - 1.0) + 9.5; /* 11.5 m/s² */
    qa_adrc_z(&p, ref, QA_R(0.9), QA_R(0.1), QA_R(-9.5), (qa_real)th, (qa_real)ph, &o);
    CHECK_NEAR(o.u_z, u, 1e-13);
    CHECK_NEAR(o.thrust_n, MASS * u / (cos(th) * cos(ph)), 1e-13);
    CHECK_NEAR(o.u_z_applied, u, 1e-13);
    CHECK(o.saturated == 0);
    /* the applied thrust reproduces u_z through the plant's own (3): (F/m) cθcφ */
    CHECK_NEAR(o.thrust_n / MASS * cos(th) * cos(ph), u, 1e-13);
}

/* Beyond the tilt guard, cθcφ is floored at tilt_cos_min: F = m u / cmin, finite even at
 * θ = π/2 (cθcφ = 0) and upside down (cθcφ = −1). */
static void test_z_tilt_guard(void)
{
    qa_adrc_z_params p = z_params();
    qa_adrc_z_out o;
    const double u = 9.81;
    qa_thrust_from_uz(&p, (qa_real)u, QA_R(1.4), QA_R(0.0), &o);       /* cos 1.4 = 0.17 < 0.5 */
    CHECK_NEAR(o.thrust_n, MASS * u / 0.5, 1e-13);
    CHECK(o.saturated == 0);
    qa_thrust_from_uz(&p, (qa_real)u, QA_R(1.5707963267948966), QA_R(0.0), &o);
    CHECK_NEAR(o.thrust_n, MASS * u / 0.5, 1e-13);
    qa_thrust_from_uz(&p, (qa_real)u, QA_R(0.0), QA_R(3.141592653589793), &o);
    CHECK_NEAR(o.thrust_n, MASS * u / 0.5, 1e-13);
    /* just inside the guard the exact formula holds: cos(1.0) cos(0.0) = 0.54 > 0.5 */
    qa_thrust_from_uz(&p, (qa_real)u, QA_R(1.0), QA_R(0.0), &o);
    CHECK_NEAR(o.thrust_n, MASS * u / cos(1.0), 1e-13);
    /* non-finite angles count as level, non-finite u_z as 0 → the thrust floor */
    qa_thrust_from_uz(&p, (qa_real)u, (qa_real)NAN, (qa_real)INFINITY, &o);
    CHECK_NEAR(o.thrust_n, MASS * u, 1e-13);
    qa_thrust_from_uz(&p, (qa_real)NAN, QA_R(0.0), QA_R(0.0), &o);
    CHECK(o.thrust_n == p.thrust_min_n);
    CHECK(o.u_z == 0);
    /* Found here and fixed (control.c, qa_thrust_from_uz): beyond the guard, u_z_applied was computed
     * with the floored cosine (cmin F / m), not with the real cθcφ that the plant applies
     * (eq. (3)), although control.h documents it as "(cθcφ/m) F_applied: the input the z
     * observer is fed". At θ = 1.4 the observer is told 9.81 m/s² while the plant gets
     * 0.17·F/m = 3.34 m/s²; the difference lands in ẑ3. Expected: */
    qa_thrust_from_uz(&p, (qa_real)u, QA_R(1.4), QA_R(0.0), &o);
    CHECK_NEAR(o.u_z_applied, cos(1.4) * o.thrust_n / MASS, 1e-12);
}

/* F clamped into [thrust_min, thrust_max], flag set, observer fed the applied thrust. */
static void test_z_saturation(void)
{
    qa_adrc_z_params p = z_params();
    qa_real ref[3] = {QA_R(5.0), QA_R(0.0), QA_R(0.0)};
    qa_adrc_z_out o;
    const double th = 0.2;
    /* 4 m below the reference: u = 9·4 + g = 45.81, F = 20.6 N > 12 N */
    qa_adrc_z(&p, ref, QA_R(1.0), QA_R(0.0), -QA_G, (qa_real)th, QA_R(0.0), &o);
    CHECK_NEAR(o.u_z, 9.0 * 4.0 + 9.81, 1e-13);
    CHECK(o.thrust_n == p.thrust_max_n);
    CHECK(o.saturated == 1);
    CHECK_NEAR(o.u_z_applied, cos(th) * 12.0 / MASS, 1e-13);
    /* far above: u < 0 → F = thrust_min = 0, applied input 0 */
    ref[0] = QA_R(-5.0);
    qa_adrc_z(&p, ref, QA_R(1.0), QA_R(0.0), -QA_G, QA_R(0.0), QA_R(0.0), &o);
    CHECK(o.thrust_n == 0 && o.saturated == 1 && o.u_z_applied == 0);
    /* a huge u_z is bounded before the division (1e9), still saturated, still finite */
    qa_thrust_from_uz(&p, (qa_real)1e30, QA_R(0.0), QA_R(0.0), &o);
    CHECK(o.thrust_n == p.thrust_max_n && o.saturated == 1 && qa_isfinite(o.u_z));
}

static void test_z_check(void)
{
    qa_adrc_z_params p = z_params();
    CHECK(qa_adrc_z_check(NULL) == QA_ERR_NULL);
    p.mass_kg = (qa_real)NAN; CHECK(qa_adrc_z_check(&p) == QA_ERR_NONFINITE); p = z_params();
    p.mass_kg = 0; CHECK(qa_adrc_z_check(&p) == QA_ERR_PARAM); p = z_params();
    p.k0z = 0; CHECK(qa_adrc_z_check(&p) == QA_ERR_NOT_HURWITZ); p = z_params();
    p.k1z = QA_R(-1.0); CHECK(qa_adrc_z_check(&p) == QA_ERR_NOT_HURWITZ); p = z_params();
    p.thrust_max_n = p.thrust_min_n; CHECK(qa_adrc_z_check(&p) == QA_ERR_PARAM); p = z_params();
    p.thrust_min_n = QA_R(-1.0); CHECK(qa_adrc_z_check(&p) == QA_ERR_PARAM); p = z_params();
    p.tilt_cos_min = 0; CHECK(qa_adrc_z_check(&p) == QA_ERR_PARAM); p = z_params();
    p.tilt_cos_min = QA_R(1.0); CHECK(qa_adrc_z_check(&p) == QA_ERR_PARAM); p = z_params();
    p.thrust_max_n = (qa_real)INFINITY; CHECK(qa_adrc_z_check(&p) == QA_ERR_NONFINITE);
}

/* (24)–(25) invert (13): θ*, φ* from (u_x, u_y, u_z, ψ) give back (u_x, u_y) through
 * qa_xy_accel_from_angles, and through the plant's own (1)–(2) with F = m u_z/(cθcφ)
 * (an independent oracle of (13)), for any ψ (the paper stresses no restriction on ψ). */
static void test_angle_references_invert_13(void)
{
    static const double psis[] = {-3.0, -1.0, 0.0, 0.7, 2.5};
    static const double uxs[] = {-3.0, -0.5, 0.0, 1.2, 4.0};
    static const double uzs[] = {5.0, 9.81, 14.0};
    int a, b, c, d;
    for (a = 0; a < 5; a++)
        for (b = 0; b < 5; b++)
            for (c = 0; c < 5; c++)
                for (d = 0; d < 3; d++) {
                    double psi = psis[a], ux = uxs[b], uy = uxs[4 - c] * 0.7, uz = uzs[d];
                    qa_real th, ph, bx, by;
                    double f_m, ax, ay, az;
                    qa_angle_references((qa_real)ux, (qa_real)uy, (qa_real)uz, (qa_real)psi, &th, &ph);
                    qa_xy_accel_from_angles(th, ph, (qa_real)psi, (qa_real)uz, &bx, &by);
                    CHECK_NEAR(bx, ux, 1e-12);
                    CHECK_NEAR(by, uy, 1e-12);
                    /* plant (1)–(3) at these angles with F/m = u_z / (cθcφ) */
                    f_m = uz / (cos((double)th) * cos((double)ph));
                    ax = f_m * (cos(psi) * sin((double)th) * cos((double)ph) + sin(psi) * sin((double)ph));
                    ay = f_m * (sin(psi) * sin((double)th) * cos((double)ph) - cos(psi) * sin((double)ph));
                    az = f_m * cos((double)th) * cos((double)ph);
                    CHECK_NEAR(ax, ux, 1e-12);
                    CHECK_NEAR(ay, uy, 1e-12);
                    CHECK_NEAR(az, uz, 1e-12);
                }
    /* closed forms: ψ = 0 → θ* = atan(u_x/u_z), φ* = atan(−u_y cos θ* /u_z);
     * ψ = π/2 → θ* = atan(u_y/u_z), φ* = atan(u_x cos θ* /u_z) */
    {
        qa_real th, ph;
        double t0 = atan(2.0 / 9.81);
        qa_angle_references(QA_R(2.0), QA_R(1.0), QA_R(9.81), QA_R(0.0), &th, &ph);
        CHECK_NEAR(th, t0, 1e-15);
        CHECK_NEAR(ph, atan(-1.0 * cos(t0) / 9.81), 1e-15);
        qa_angle_references(QA_R(2.0), QA_R(1.0), QA_R(9.81), QA_R(1.5707963267948966), &th, &ph);
        t0 = atan(1.0 / 9.81);
        CHECK_NEAR(th, t0, 1e-15);
        CHECK_NEAR(ph, atan(2.0 * cos(t0) / 9.81), 1e-15);
    }
}

/* Inside the angle limit: no flag and u_applied = u bit for bit; beyond it: the angle is
 * clamped, flagged, and u_applied is what the clamped angles really produce (13). */
static void test_xy_saturation_and_guard(void)
{
    qa_adrc_xy_params p = xy_params();
    qa_adrc_xy_out o;
    qa_real u[2] = {QA_R(1.0), QA_R(-0.5)};
    CHECK(qa_adrc_xy_check(&p) == QA_OK);
    qa_xy_angles_saturated(&p, u, QA_G, QA_R(0.3), &o);
    CHECK(o.saturated == 0);
    CHECK(o.u_applied[0] == u[0] && o.u_applied[1] == u[1]);
    /* u_x = 20 m/s² at ψ = 0 needs θ* = atan(20/g) = 1.11 rad > 0.6 */
    u[0] = QA_R(20.0); u[1] = QA_R(0.0);
    qa_xy_angles_saturated(&p, u, QA_G, QA_R(0.0), &o);
    CHECK(o.saturated == 1);
    CHECK(o.theta_ref == p.angle_max_rad);
    CHECK_NEAR(o.phi_ref, 0.0, 1e-15);
    CHECK_NEAR(o.u_applied[0], 9.81 * tan(0.6), 1e-13);
    CHECK_NEAR(o.u_applied[1], 0.0, 1e-13);
    CHECK(o.u[0] == u[0]);
    /* negative side, roll: u_y = +20 at ψ = 0 → φ* = −atan(20 cos θ* /g) clamped to −0.6 */
    u[0] = QA_R(0.0); u[1] = QA_R(20.0);
    qa_xy_angles_saturated(&p, u, QA_G, QA_R(0.0), &o);
    CHECK(o.saturated == 1 && o.phi_ref == -p.angle_max_rad);
    CHECK_NEAR(o.u_applied[1], 9.81 * tan(0.6), 1e-13);
    /* u_z guard: u_z ≤ 0 (free fall commanded) is floored at u_z_min = 1 */
    u[0] = QA_R(0.3); u[1] = QA_R(0.0);
    qa_xy_angles_saturated(&p, u, QA_R(-2.0), QA_R(0.0), &o);
    CHECK_NEAR(o.theta_ref, atan(0.3 / 1.0), 1e-15);
    CHECK(o.saturated == 0);
    qa_xy_angles_saturated(&p, u, (qa_real)NAN, QA_R(0.0), &o);
    CHECK_NEAR(o.theta_ref, atan(0.3 / 1.0), 1e-15);
    /* non-finite u counts as 0: level */
    u[0] = (qa_real)NAN; u[1] = (qa_real)INFINITY;
    qa_xy_angles_saturated(&p, u, QA_G, QA_R(0.0), &o);
    CHECK(o.theta_ref == 0 && o.phi_ref == 0 && o.saturated == 0);
}

/* eq. (23) per axis, and the disturbance estimate cancelled at zero error. */
static void test_xy_law_closed_form(void)
{
    qa_adrc_xy_params p = xy_params();
    qa_adrc_xy_out o;
    qa_real rp[2] = {QA_R(1.0), QA_R(-1.0)}, rv[2] = {QA_R(0.3), QA_R(0.1)}, ra[2] = {QA_R(-0.2), QA_R(0.4)};
    qa_real q[2] = {QA_R(0.8), QA_R(-0.9)}, vh[2] = {QA_R(0.1), QA_R(0.3)}, xh[2] = {QA_R(0.05), QA_R(-0.15)};
    double ux = -0.2 - 3.0 * (0.1 - 0.3) - 2.25 * (0.8 - 1.0) - 0.05;   /* 0.8 */
    double uy = 0.4 - 4.0 * (0.3 - 0.1) - 4.0 * (-0.9 + 1.0) + 0.15;    /* −0.65 */
    qa_real th, ph;
    qa_adrc_xy(&p, rp, rv, ra, q, vh, xh, QA_G, QA_R(0.4), &o);
    CHECK_NEAR(o.u[0], ux, 1e-14);
    CHECK_NEAR(o.u[1], uy, 1e-14);
    qa_angle_references((qa_real)ux, (qa_real)uy, QA_G, QA_R(0.4), &th, &ph);
    CHECK_NEAR(o.theta_ref, th, 1e-14);
    CHECK_NEAR(o.phi_ref, ph, 1e-14);
    /* at the reference with exact velocity: u = q̈* − ξ̂ */
    qa_adrc_xy(&p, rp, rv, ra, rp, rv, xh, QA_G, QA_R(0.0), &o);
    CHECK_NEAR(o.u[0], -0.2 - 0.05, 1e-15);
    CHECK_NEAR(o.u[1], 0.4 + 0.15, 1e-15);
    /* at rest on the reference with no disturbance: level, exactly */
    ra[0] = ra[1] = 0; xh[0] = xh[1] = 0;
    qa_adrc_xy(&p, rp, rv, ra, rp, rv, xh, QA_G, QA_R(1.0), &o);
    CHECK(o.theta_ref == 0 && o.phi_ref == 0);
}

static void test_xy_check(void)
{
    qa_adrc_xy_params p = xy_params();
    CHECK(qa_adrc_xy_check(NULL) == QA_ERR_NULL);
    p.k0[1] = 0; CHECK(qa_adrc_xy_check(&p) == QA_ERR_NOT_HURWITZ); p = xy_params();
    p.k1[0] = (qa_real)NAN; CHECK(qa_adrc_xy_check(&p) == QA_ERR_NONFINITE); p = xy_params();
    p.angle_max_rad = QA_R(1.5); CHECK(qa_adrc_xy_check(&p) == QA_ERR_PARAM); p = xy_params();
    p.angle_max_rad = 0; CHECK(qa_adrc_xy_check(&p) == QA_ERR_PARAM); p = xy_params();
    p.u_z_min = 0; CHECK(qa_adrc_xy_check(&p) == QA_ERR_PARAM);
}

/* eq. (32) and its clamp. */
static void test_attitude_law(void)
{
    qa_adrc_att_params p;
    p.k0 = QA_R(400.0); p.k1 = QA_R(40.0); p.tau_max = QA_R(100.0);
    CHECK(qa_adrc_att_check(&p) == QA_OK);
    CHECK_NEAR(qa_adrc_attitude(&p, QA_R(0.01), QA_R(-0.2), QA_R(0.5)), -40.0 * -0.2 - 400.0 * 0.01 - 0.5, 1e-13);
    CHECK(qa_adrc_attitude(&p, QA_R(1.0), QA_R(0.0), QA_R(0.0)) == -p.tau_max);
    CHECK(qa_adrc_attitude(&p, QA_R(-1.0), QA_R(0.0), QA_R(0.0)) == p.tau_max);
    CHECK_NEAR(qa_adrc_attitude(&p, (qa_real)NAN, (qa_real)NAN, QA_R(2.0)), -2.0, 1e-15);
    p.k1 = 0; CHECK(qa_adrc_att_check(&p) == QA_ERR_NOT_HURWITZ);
    p.k1 = QA_R(40.0); p.tau_max = 0; CHECK(qa_adrc_att_check(&p) == QA_ERR_PARAM);
    CHECK(qa_adrc_att_check(NULL) == QA_ERR_NULL);
}

/* Discrete closed loop of the z law (12) on the double integrator z̈ = F/m + ξz with the
 * exact velocity and ξz = −g known: the error obeys, sampled every T with F held,
 *   x[k+1] = Φ x[k],  Φ = [[1 − k0T²/2, T − k1T²/2], [−k0T, 1 − k1T]],
 * whose characteristic polynomial z² − (2 − k1T − k0T²/2) z + (1 − k1T + k0T²/2) is the
 * exact ZOH discretization of s² + k1 s + k0. Its roots tend to exp(s_i T), s_i the
 * designed poles, with an error of order T: the continuous-equivalent poles ln(z_i)/T
 * must approach s_i linearly (error halves with T). */
static void zoh_loop_matrix(double T, double k0, double k1, double phi[2][2])
{
    qa_adrc_z_params p = z_params();
    int col;
    p.k0z = (qa_real)k0; p.k1z = (qa_real)k1;
    p.thrust_max_n = QA_R(1000.0);
    for (col = 0; col < 2; col++) {
        qa_real ref[3] = {QA_R(1.0), QA_R(0.0), QA_R(0.0)};
        qa_adrc_z_out o;
        double e0 = col == 0 ? 1.0 : 0.0, v0 = col == 1 ? 1.0 : 0.0, a;
        qa_adrc_z(&p, ref, (qa_real)(1.0 + e0), (qa_real)v0, -QA_G, QA_R(0.0), QA_R(0.0), &o);
        a = (double)o.thrust_n / (double)p.mass_kg - 9.81;  /* plant (3) at level with ξz = −g */
        phi[0][col] = e0 + v0 * T + 0.5 * a * T * T;
        phi[1][col] = v0 + a * T;
    }
}

/* continuous-equivalent poles ln(z)/T of a 2×2 transition with real eigenvalues */
static void cont_poles(double phi[2][2], double T, double s[2])
{
    double tr = phi[0][0] + phi[1][1], det = phi[0][0] * phi[1][1] - phi[0][1] * phi[1][0];
    double disc = tr * tr / 4 - det;
    double r = sqrt(disc > 0 ? disc : 0);
    s[0] = log(tr / 2 + r) / T;   /* slow */
    s[1] = log(tr / 2 - r) / T;   /* fast */
}

static void test_closed_loop_poles(void)
{
    const double k0 = 4.0, k1 = 5.0;           /* s² + 5 s + 4 = (s + 1)(s + 4) */
    /* the designed poles: the roots of s² + k1 s + k0, slow then fast */
    const double s_design[2] = {(-k1 + sqrt(k1 * k1 - 4 * k0)) / 2, (-k1 - sqrt(k1 * k1 - 4 * k0)) / 2};
    double T, err[2][2];
    int it, i;
    for (it = 0; it < 2; it++) {
        double phi[2][2], s[2], tr, det;
        T = it == 0 ? 0.01 : 0.005;
        zoh_loop_matrix(T, k0, k1, phi);
        tr = phi[0][0] + phi[1][1];
        det = phi[0][0] * phi[1][1] - phi[0][1] * phi[1][0];
        CHECK_NEAR(tr, 2.0 - k1 * T - k0 * T * T / 2, 1e-13);
        CHECK_NEAR(det, 1.0 - k1 * T + k0 * T * T / 2, 1e-13);
        cont_poles(phi, T, s);
        for (i = 0; i < 2; i++) {
            err[it][i] = s[i] - s_design[i];
            printf("closed loop T = %g: pole %d ln(z)/T = %.6f (designed %.1f)\n", T, i, s[i], s_design[i]);
            /* within k1·T of the designed pole, relative */
            CHECK(fabs(err[it][i]) <= k1 * T * fabs(s_design[i]));
        }
    }
    /* first order in T: the error halves when T halves (to 10 %); in single precision
     * the slow pole's error (0.2 % of 1 rad/s at T = 5 ms) is below the resolution of
     * ln(z)/T from float entries (u/T ≈ 1e-5 rad/s · condition), so only the fast one */
    for (i = QA_TEST_SINGLE ? 1 : 0; i < 2; i++)
        CHECK_NEAR(err[0][i] / err[1][i], 2.0, 0.2);
    /* and the loop run for 3 s at 1 ms tracks the continuous solution of
     * ë + k1 ė + k0 e = 0, e(0) = 1, ė(0) = 0: e(t) = (4 e^(−t) − e^(−4t))/3, to O(T) */
    {
        qa_adrc_z_params p = z_params();
        qa_real ref[3] = {QA_R(0.0), QA_R(0.0), QA_R(0.0)};
        double z = 1.0, v = 0.0, maxdev = 0;
        int k;
        p.k0z = (qa_real)k0; p.k1z = (qa_real)k1; p.thrust_max_n = QA_R(1000.0);
        T = 1e-3;
        for (k = 0; k < 3000; k++) {
            qa_adrc_z_out o;
            double t = k * T, a, exact = (4.0 * exp(-t) - exp(-4.0 * t)) / 3.0;
            if (fabs(z - exact) > maxdev) maxdev = fabs(z - exact);
            qa_adrc_z(&p, ref, (qa_real)z, (qa_real)v, -QA_G, QA_R(0.0), QA_R(0.0), &o);
            a = (double)o.thrust_n / (double)p.mass_kg - 9.81;
            z += v * T + 0.5 * a * T * T;
            v += a * T;
        }
        printf("closed loop 1 ms: max |e - e_continuous| = %.3g\n", maxdev);
        /* the ZOH acts as a delay of T/2 on the damping term k1 ė: the deviation stays below
         * k1 T/2 · max|ė|, max|ė| = 0.63 m/s at t = ln(4)/3 */
        CHECK(maxdev < k1 * T / 2 * 0.63);
        CHECK_NEAR_N(z, (4.0 * exp(-3.0) - exp(-12.0)) / 3.0, k1 * T / 2 * 0.63, 3000 * 4);
    }
}

/* §5 default gains: k1 = 7 L^(2/3), k2 = 5 L^(1/2), k3 = 2.3 L, k4 = 1.1 L. */
static void test_ct_gains(void)
{
    qa_ct_params p;
    CHECK(qa_ct_gains_from_L(QA_R(1.0), &p) == QA_OK);
    CHECK_NEAR(p.k1, 7.0, 1e-15);
    CHECK_NEAR(p.k2, 5.0, 1e-15);
    CHECK_NEAR(p.k3, 2.3, 1e-15);
    CHECK_NEAR(p.k4, 1.1, 1e-15);
    CHECK(qa_ct_gains_from_L(QA_R(8.0), &p) == QA_OK);
    CHECK_NEAR(p.k1, 28.0, 1e-13);                 /* 7 · 8^(2/3) = 7 · 4 */
    CHECK_NEAR(p.k2, 5.0 * sqrt(8.0), 1e-13);
    CHECK_NEAR(p.k3, 18.4, 1e-13);
    CHECK_NEAR(p.k4, 8.8, 1e-13);
    CHECK(qa_ct_gains_from_L(QA_R(0.0), &p) == QA_ERR_PARAM);
    CHECK(qa_ct_gains_from_L(QA_R(-1.0), &p) == QA_ERR_PARAM);
    CHECK(qa_ct_gains_from_L((qa_real)NAN, &p) == QA_ERR_NONFINITE);
    CHECK(qa_ct_gains_from_L(QA_R(1.0), NULL) == QA_ERR_NULL);
    CHECK(qa_ct_gains_from_L(QA_R(1.0), &p) == QA_OK);
    p.nu_max = QA_R(10.0); p.out_max = QA_R(50.0);
    CHECK(qa_ct_check(&p) == QA_OK);
    p.k4 = p.k3; CHECK(qa_ct_check(&p) == QA_ERR_PARAM);  /* needs k3 > k4 */
    p.k4 = QA_R(1.1); p.nu_max = 0; CHECK(qa_ct_check(&p) == QA_ERR_PARAM);
    p.nu_max = (qa_real)NAN; CHECK(qa_ct_check(&p) == QA_ERR_NONFINITE);
}

/* One CT step by hand: v = ff − k1⌈σ⌋^(1/3) − k2⌈σ̇⌋^(1/2) + ν, then ν += dt(−k3 sgn σ − k4 sgn σ̇),
 * ν clamped to nu_max and v to out_max. */
static void test_ct_step(void)
{
    qa_ct_params p;
    qa_ct_state s = {0};
    const double dt = 1e-3;
    double v;
    CHECK(qa_ct_gains_from_L(QA_R(1.0), &p) == QA_OK);
    p.nu_max = QA_R(0.5); p.out_max = QA_R(3.0);
    /* σ = 0.008 → ⌈σ⌋^(1/3) = 0.2; σ̇ = −0.04 → ⌈σ̇⌋^(1/2) = −0.2 */
    v = qa_ct_step(&p, &s, QA_R(0.008), QA_R(-0.04), QA_R(0.5), (qa_real)dt);
    CHECK_NEAR(v, 0.5 - 7.0 * 0.2 + 5.0 * 0.2, 1e-13);
    CHECK_NEAR(s.nu, dt * (-2.3 + 1.1), 1e-15);
    v = qa_ct_step(&p, &s, QA_R(0.008), QA_R(-0.04), QA_R(0.5), (qa_real)dt);
    CHECK_NEAR(v, 0.5 - 7.0 * 0.2 + 5.0 * 0.2 + dt * (-1.2), 1e-13);
    /* the integral is clamped at nu_max: 1000 steps of −3.4/s would reach −3.4 */
    {
        int k;
        for (k = 0; k < 1000; k++) (void)qa_ct_step(&p, &s, QA_R(1.0), QA_R(1.0), QA_R(0.0), (qa_real)dt);
        CHECK(s.nu == -p.nu_max);
    }
    /* output clamp, and non-finite inputs count as 0 (then only ν and ff remain) */
    CHECK(qa_ct_step(&p, &s, QA_R(-100.0), QA_R(0.0), QA_R(0.0), (qa_real)dt) == p.out_max);
    s.nu = 0;
    CHECK(qa_ct_step(&p, &s, (qa_real)NAN, (qa_real)NAN, QA_R(0.25), QA_R(0.0)) == QA_R(0.25));
    CHECK(s.nu == 0);  /* dt = 0: no integration */
}

/* CT on the double integrator σ̈ = v + d(t), d = 0.5 sin t (|ḋ| ≤ 0.5 < L = 2): σ and σ̇ reach
 * zero in finite time and stay there to the discretization's accuracy (O(dt³), O(dt²)),
 * and ν takes over −d. */
static void test_ct_double_integrator(void)
{
    qa_ct_params p;
    qa_ct_state s = {0};
    const double dt = 1e-4;
    double x = 1.0, v = 0.0, max_x = 0, max_v = 0, max_nu = 0;
    int k;
    CHECK(qa_ct_gains_from_L(QA_R(2.0), &p) == QA_OK);
    p.nu_max = QA_R(10.0); p.out_max = QA_R(100.0);
    for (k = 0; k < 100000; k++) {
        double t = k * dt, d = 0.5 * sin(t), a;
        if (t > 6.0) {
            if (fabs(x) > max_x) max_x = fabs(x);
            if (fabs(v) > max_v) max_v = fabs(v);
            if (fabs((double)s.nu + d) > max_nu) max_nu = fabs((double)s.nu + d);
        }
        a = (double)qa_ct_step(&p, &s, (qa_real)x, (qa_real)v, QA_R(0.0), (qa_real)dt) + d;
        x += v * dt + 0.5 * a * dt * dt;
        v += a * dt;
    }
    printf("CT on a double integrator, t > 6 s: max |sigma| %.3g, |sigma'| %.3g, |nu + d| %.3g\n", max_x, max_v, max_nu);
    CHECK(max_x < 1e-5);
    CHECK(max_v < 1e-3);
    CHECK(max_nu < 0.01);
}

/* Levant's differentiator on f = 1 + 2t + sin 2t (|f̈| ≤ 4 < L = 5): first sample returns
 * 0 and seeds z0; after convergence |z1 − ḟ| = O(L dt). */
static void test_red(void)
{
    qa_red d;
    const double dt = 1e-3, L = 5.0;
    double maxerr = 0;
    int k;
    qa_red_init(&d, (qa_real)L);
    CHECK(d.started == 0);
    CHECK(qa_red_step(&d, QA_R(1.0), (qa_real)dt) == 0);
    CHECK(d.started == 1 && d.z0 == QA_R(1.0));
    for (k = 1; k <= 10000; k++) {
        double t = k * dt, z1 = (double)qa_red_step(&d, (qa_real)(1.0 + 2.0 * t + sin(2.0 * t)), (qa_real)dt);
        if (t > 5.0 && fabs(z1 - (2.0 + 2.0 * cos(2.0 * t))) > maxerr) maxerr = fabs(z1 - (2.0 + 2.0 * cos(2.0 * t)));
    }
    printf("RED: max |z1 - f'| over 5..10 s: %.3g (L dt = %.3g)\n", maxerr, L * dt);
    CHECK(maxerr < 10.0 * L * dt);
    /* a non-finite sample or dt leaves the estimate untouched */
    {
        qa_real z1 = d.z1;
        CHECK(qa_red_step(&d, (qa_real)NAN, (qa_real)dt) == z1);
        CHECK(qa_red_step(&d, QA_R(1.0), QA_R(0.0)) == z1);
    }
    qa_red_init(&d, QA_R(-1.0));
    CHECK(d.L == QA_R(1.0));
}

static qa_pid_params pid_params(void)
{
    qa_pid_params p;
    p.kp = QA_R(2.0); p.ki = QA_R(10.0); p.kd = QA_R(0.5);
    p.i_limit = QA_R(1.0); p.out_limit = QA_R(5.0); p.d_cutoff_hz = 0;
    return p;
}

/* u = kp e + ki ∫e + kd d(−meas)/dt by hand over two steps. */
static void test_pid_terms(void)
{
    qa_pid_params p = pid_params();
    qa_pid_state s = {0};
    CHECK(qa_pid_check(&p) == QA_OK);
    /* first sample: no derivative yet; I = ki e dt */
    CHECK_NEAR(qa_pid_step(&p, &s, QA_R(1.0), QA_R(0.2), (qa_real)NAN, QA_R(0.01)), 2.0 * 0.8 + 10.0 * 0.8 * 0.01, 1e-14);
    /* meas 0.2 → 0.3 in 10 ms: D = kd · (−10 m/s) */
    CHECK_NEAR(qa_pid_step(&p, &s, QA_R(1.0), QA_R(0.3), (qa_real)NAN, QA_R(0.01)),
               2.0 * 0.7 + 10.0 * (0.8 + 0.7) * 0.01 + 0.5 * -10.0, 1e-12);
    /* a finite rate measurement replaces the difference */
    CHECK_NEAR(qa_pid_step(&p, &s, QA_R(1.0), QA_R(0.3), QA_R(3.0), QA_R(0.01)),
               2.0 * 0.7 + 10.0 * (0.8 + 0.7 + 0.7) * 0.01 + 0.5 * -3.0, 1e-12);
}

/* The I term is clamped at ±i_limit (it never winds beyond), and unwinds at once when the
 * error changes sign; the output is clamped at ±out_limit. */
static void test_pid_integrator_limit(void)
{
    qa_pid_params p = pid_params();
    qa_pid_state s = {0};
    int k;
    double u = 0;
    p.kd = 0;
    for (k = 0; k < 100; k++) u = qa_pid_step(&p, &s, QA_R(1.0), QA_R(0.0), (qa_real)NAN, QA_R(0.01));
    CHECK(s.integ == p.i_limit);            /* 100 steps of ki e dt = 0.1 would give 10 */
    CHECK_NEAR(u, 2.0 * 1.0 + 1.0, 1e-15);
    u = qa_pid_step(&p, &s, QA_R(0.0), QA_R(1.0), (qa_real)NAN, QA_R(0.01));
    CHECK_NEAR(s.integ, 1.0 - 0.1, 1e-15);
    CHECK_NEAR(u, -2.0 + 0.9, 1e-15);
    p.kp = QA_R(100.0);
    CHECK(qa_pid_step(&p, &s, QA_R(1.0), QA_R(0.0), (qa_real)NAN, QA_R(0.01)) == p.out_limit);
    CHECK(qa_pid_step(&p, &s, QA_R(-1.0), QA_R(0.0), (qa_real)NAN, QA_R(0.01)) == -p.out_limit);
}

/* Derivative on measurement: a setpoint step gives no D kick. With the PT1 filter at fc,
 * a measurement ramp's D term rises as d_raw (1 − (1 − α)^n), α = dt/(RC + dt). */
static void test_pid_derivative(void)
{
    qa_pid_params p = pid_params();
    qa_pid_state s = {0};
    const double dt = 1e-3, fc = 10.0, rc = 1.0 / (2.0 * 3.14159265358979323846 * fc);
    const double alpha = dt / (rc + dt), rate = 2.0;
    int k;
    p.kp = 0; p.ki = 0; p.kd = QA_R(1.0);
    (void)qa_pid_step(&p, &s, QA_R(0.0), QA_R(0.5), (qa_real)NAN, (qa_real)dt);
    CHECK(qa_pid_step(&p, &s, QA_R(10.0), QA_R(0.5), (qa_real)NAN, (qa_real)dt) == 0);
    s.started = 0;
    p.d_cutoff_hz = (qa_real)fc;
    p.out_limit = QA_R(100.0);
    (void)qa_pid_step(&p, &s, QA_R(0.0), QA_R(0.0), (qa_real)NAN, (qa_real)dt);
    for (k = 1; k <= 50; k++) {
        double u = qa_pid_step(&p, &s, QA_R(0.0), (qa_real)(rate * k * dt), (qa_real)NAN, (qa_real)dt);
        /* each step divides a difference of two rounded samples by dt: in float that is
         * u·|meas|/dt ≈ 6e-6 m / 1e-3 s relative to 2 m/s: n = 1/dt-scaled roundings */
        CHECK_NEAR_N(u, -rate * (1.0 - pow(1.0 - alpha, k)), 1e-12, 2.0 * k * (0.1 / dt));
    }
}

/* Cascaded attitude PID: rate setpoint −kp_angle e limited to ±rate_max, then the rate PID. */
static void test_pid_attitude(void)
{
    qa_pid_att_params p;
    qa_pid_state s = {0};
    p.kp_angle = QA_R(20.0); p.rate_max = QA_R(10.0);
    p.rate.kp = QA_R(40.0); p.rate.ki = 0; p.rate.kd = 0;
    p.rate.i_limit = QA_R(20.0); p.rate.out_limit = QA_R(200.0); p.rate.d_cutoff_hz = 0;
    CHECK(qa_pid_att_check(&p) == QA_OK);
    CHECK_NEAR(qa_pid_attitude(&p, &s, QA_R(0.1), QA_R(0.5), QA_R(0.001)), 40.0 * (-2.0 - 0.5), 1e-13);
    /* rate setpoint limited to −10 rad/s: 40 (−10 − 0.5) = −420, then the output limit */
    CHECK(qa_pid_attitude(&p, &s, QA_R(1.0), QA_R(0.5), QA_R(0.001)) == -p.rate.out_limit);
    CHECK_NEAR(qa_pid_attitude(&p, &s, QA_R(0.3), QA_R(-2.0), QA_R(0.001)), 40.0 * (-6.0 + 2.0), 1e-13);
    p.kp_angle = 0; CHECK(qa_pid_att_check(&p) == QA_ERR_PARAM);
    p.kp_angle = QA_R(20.0); p.rate.out_limit = 0; CHECK(qa_pid_att_check(&p) == QA_ERR_PARAM);
    /* Found here and fixed (control.c, qa_pid_attitude): the rate loop was called with rate_meas both as
     * its measurement and as the measurement's derivative, so its D term was −kd · rate (a
     * second proportional term) instead of −kd · d(rate)/dt. At a constant rate of
     * 2 rad/s, with kp = ki = 0 and kd = 0.1, the D term must be 0; it is −0.2. Latent
     * with the scenarios' kd = 0 for the rate loop. */
    p.rate.kp = 0; p.rate.kd = QA_R(0.1); p.kp_angle = QA_R(1e-9); p.rate.out_limit = QA_R(200.0);
    s.started = 0;
    (void)qa_pid_attitude(&p, &s, QA_R(0.0), QA_R(2.0), QA_R(0.001));
    CHECK_NEAR(qa_pid_attitude(&p, &s, QA_R(0.0), QA_R(2.0), QA_R(0.001)), 0.0, 1e-12);
}

static void test_pid_check(void)
{
    qa_pid_params p = pid_params();
    CHECK(qa_pid_check(NULL) == QA_ERR_NULL);
    p.kp = QA_R(-1.0); CHECK(qa_pid_check(&p) == QA_ERR_PARAM); p = pid_params();
    p.i_limit = QA_R(-1.0); CHECK(qa_pid_check(&p) == QA_ERR_PARAM); p = pid_params();
    p.out_limit = 0; CHECK(qa_pid_check(&p) == QA_ERR_PARAM); p = pid_params();
    p.d_cutoff_hz = (qa_real)NAN; CHECK(qa_pid_check(&p) == QA_ERR_NONFINITE);
}

int main(void)
{
    test_z_hover_is_mg();
    test_z_law_closed_form();
    test_z_tilt_guard();
    test_z_saturation();
    test_z_check();
    test_angle_references_invert_13();
    test_xy_saturation_and_guard();
    test_xy_law_closed_form();
    test_xy_check();
    test_attitude_law();
    test_closed_loop_poles();
    test_ct_gains();
    test_ct_step();
    test_ct_double_integrator();
    test_red();
    test_pid_terms();
    test_pid_integrator_limit();
    test_pid_derivative();
    test_pid_attitude();
    test_pid_check();
    TEST_MAIN_END();
}
