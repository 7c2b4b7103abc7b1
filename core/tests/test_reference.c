/* Tests of the reference trajectories (reference.c): the smooth step β of §8 against its
 * closed forms (β is the regularised incomplete beta I_s(5, 6), β' = 1260 s⁴(1 − s)⁵),
 * each primitive's position and derivatives against closed forms and central differences,
 * the §8 flight timeline's segment switching, and the yaw profile. */
#include <string.h>
#include "quadadrc/reference.h"
#include "qa_test.h"

#define TWO_PI 6.283185307179586
#define FD_H (QA_TEST_SINGLE ? 1e-2 : 1e-4)

static double binom10(int j)
{
    static const double c[11] = {1, 10, 45, 120, 210, 252, 210, 120, 45, 10, 1};
    return c[j];
}

/* β(s) = P(Binomial(10, s) ≥ 5) = Σ_{j=5}^{10} C(10, j) s^j (1 − s)^(10 − j), and its
 * derivatives from β' = 1260 s⁴ (1 − s)⁵ differentiated by hand:
 *   β''  = 1260 s³ (1 − s)⁴ (4 − 9 s)
 *   β''' = 1260 s² (1 − s)³ (12 − 64 s + 72 s²)
 *   β⁗  = 1260 s (1 − s)² [2 (1 − s) g − 3 s g + s (1 − s) g'],  g = 12 − 64 s + 72 s² */
static void beta_oracle(double s, double d[5])
{
    double q = 1.0 - s, g = 12.0 - 64.0 * s + 72.0 * s * s, gp = -64.0 + 144.0 * s;
    int j;
    d[0] = 0;
    for (j = 5; j <= 10; j++) d[0] += binom10(j) * pow(s, j) * pow(q, 10 - j);
    d[1] = 1260.0 * pow(s, 4) * pow(q, 5);
    d[2] = 1260.0 * pow(s, 3) * pow(q, 4) * (4.0 - 9.0 * s);
    d[3] = 1260.0 * s * s * q * q * q * g;
    d[4] = 1260.0 * s * q * q * (2.0 * q * g - 3.0 * s * g + s * q * gp);
}

/* Σ |terms| of the j-th derivative's power form: the scale its rounding is relative to
 * (the power form cancels: at s ≈ 1 its fourth derivative sums terms of 10⁶ into 10²) */
static double beta_condition(double s, int j)
{
    static const double c[11] = {0, 0, 0, 0, 0, 252, -1050, 1800, -1575, 700, -126};
    double sum = 0;
    int k, m;
    for (k = 5; k <= 10; k++) {
        double f = fabs(c[k]);
        for (m = 0; m < j; m++) f *= k - m;
        sum += f * pow(s, k - j);
    }
    return sum;
}

/* β at and beyond its ends: 0 and 1 with every derivative 0 (the clip), and the closed
 * forms inside, in particular β(1/2) = 319/512 (β is not symmetric: its peak velocity
 * 1260 (4/9)⁴ (5/9)⁵ = 2.6018 is at s = 4/9). */
static void test_smooth_step(void)
{
    qa_real d[5];
    double o[5];
    int k, i;
    qa_smooth_step(QA_R(0.0), d);
    for (k = 0; k < 5; k++) CHECK(d[k] == 0);
    qa_smooth_step(QA_R(1.0), d);
    CHECK(d[0] == 1);
    for (k = 1; k < 5; k++) CHECK(d[k] == 0);
    qa_smooth_step(QA_R(-0.5), d);
    for (k = 0; k < 5; k++) CHECK(d[k] == 0);
    qa_smooth_step(QA_R(7.0), d);
    CHECK(d[0] == 1 && d[1] == 0 && d[4] == 0);
    qa_smooth_step((qa_real)NAN, d);
    CHECK(d[0] == 0 && d[1] == 0);
    qa_smooth_step(QA_R(0.5), d);
    CHECK_NEAR(d[0], 319.0 / 512.0, 1e-15);
    CHECK_NEAR(d[1], 2.4609375, 1e-14);
    CHECK_NEAR(d[2], -4.921875, 1e-13);
    CHECK_NEAR(d[3], -78.75, 1e-12);
    CHECK_NEAR(d[4], 472.5, 1e-12);
    qa_smooth_step((qa_real)(4.0 / 9.0), d);
    CHECK_NEAR(d[1], 1260.0 * pow(4.0 / 9.0, 4) * pow(5.0 / 9.0, 5), 1e-13);
    CHECK_NEAR_N(d[2], 0.0, 1e-12, 12.0 * beta_condition(4.0 / 9.0, 2));
    /* everywhere on a grid, against the oracle, to the rounding of the power form */
    for (i = 1; i < 200; i++) {
        double s = i / 200.0;
        qa_smooth_step((qa_real)s, d);
        beta_oracle(s, o);
        for (k = 0; k < 5; k++) {
            double cond = beta_condition(s, k);
            CHECK_NEAR_N(d[k], o[k], 1e-12 * (cond > 1 ? cond : 1), 12.0 * cond / (fabs(o[k]) > 1 ? fabs(o[k]) : 1));
        }
        /* a monotone rise inside [0, 1], to the rounding of the power form */
        CHECK(d[0] > 0 && (double)d[0] < 1.0 + qa_test_tol(0.0, 12.0, beta_condition(s, 0)));
        CHECK((double)d[1] > -qa_test_tol(0.0, 12.0, beta_condition(s, 1)));
    }
    /* Found here and fixed (reference.c, qa_smooth_step): the power form Σ c_k s^k cancelled near s = 1
     * (Σ|c_k| = 5503 for β, 4.6e4 for β'), so β leaves [0, 1] and β' changes sign there.
     * In single precision β overshoots 1 by 1.0e-4 at s = 0.9875 and β' is −8.1e-4 at
     * s = 0.988: the §8 rise (0.95 m over 10 s) ends 0.1 mm above its target with its
     * velocity reversed (439 of these 1000 samples fail); in double the same happens at
     * the 1e-13 level (11 samples fail), physically nothing. The factored forms
     * (β' = 1260 s⁴(1 − s)⁵, the Bernstein form of β) do not cancel. Expected: */
    for (i = 9000; i < 10000; i++) {
        qa_smooth_step((qa_real)(i / 10000.0), d);
        CHECK(d[0] <= 1 && d[1] >= 0);
    }
    /* continuity at the ends: just inside, the derivatives are already small
     * (β^(k) ~ s^(5−k) at 0 and (1 − s)^(5−k) at 1) */
    qa_smooth_step(QA_R(1e-3), d);
    CHECK(fabs((double)d[4]) < 1260.0 * 24.0 * 1e-3 * 1.01);
    qa_smooth_step(QA_R(0.999), d);
    beta_oracle(0.999, o);       /* 1 − 2.1e-13 and 1.26e-12 */
    CHECK_NEAR_N(d[0], o[0], 12.0 * 1.1e-16 * beta_condition(0.999, 0), 12.0 * beta_condition(0.999, 0));
    CHECK_NEAR_N(d[1], o[1], 12.0 * 1.1e-16 * beta_condition(0.999, 1), 12.0 * beta_condition(0.999, 1));
}

/* vel, acc, jerk, snap are the derivatives of pos, vel, acc, jerk (and yaw_rate, yaw_acc
 * of yaw) by central differences: |fd − f'| ≤ h² B/6 + rounding, B a bound of the third
 * derivative of the differenced signal, S the scale of its rounding, h the step. */
static void check_fd(const qa_reference *r, double t, double h, double B, double S)
{
    const double tol = h * h * B / 6.0 + 8.0 * (QA_TEST_SINGLE ? QA_TEST_U : 1.1e-16) * S / h;
    qa_ref_sample a, b, c;
    int i;
    qa_reference_eval(r, (qa_real)(t - h), &a);
    qa_reference_eval(r, (qa_real)t, &c);
    qa_reference_eval(r, (qa_real)(t + h), &b);
    for (i = 0; i < 3; i++) {
        CHECK_NEAR((b.pos[i] - a.pos[i]) / (2 * h), c.vel[i], tol);
        CHECK_NEAR((b.vel[i] - a.vel[i]) / (2 * h), c.acc[i], tol);
        CHECK_NEAR((b.acc[i] - a.acc[i]) / (2 * h), c.jerk[i], tol);
        CHECK_NEAR((b.jerk[i] - a.jerk[i]) / (2 * h), c.snap[i], tol);
    }
    CHECK_NEAR((b.yaw - a.yaw) / (2 * h), c.yaw_rate, tol);
    CHECK_NEAR((b.yaw_rate - a.yaw_rate) / (2 * h), c.yaw_acc, tol);
}

static qa_reference single(int kind)
{
    qa_reference r;
    memset(&r, 0, sizeof r);
    r.count = 1;
    r.seg[0].kind = kind;
    return r;
}

/* hold: p0 and zero derivatives; the yaw profile is independent of the kind */
static void test_hold_and_yaw(void)
{
    qa_reference r = single(QA_REF_HOLD);
    qa_ref_sample o;
    const double t = 3.0;
    int i;
    r.seg[0].p0[0] = QA_R(0.5); r.seg[0].p0[1] = QA_R(-1.0); r.seg[0].p0[2] = QA_R(1.0);
    r.seg[0].yaw0 = QA_R(0.3); r.seg[0].yaw_rate = QA_R(0.1);
    r.seg[0].yaw_amp = QA_R(0.4); r.seg[0].yaw_freq = QA_R(0.7); r.seg[0].yaw_phase = QA_R(0.2);
    CHECK(qa_reference_check(&r) == QA_OK);
    qa_reference_eval(&r, (qa_real)t, &o);
    for (i = 0; i < 3; i++) {
        CHECK(o.pos[i] == r.seg[0].p0[i]);
        CHECK(o.vel[i] == 0 && o.acc[i] == 0 && o.jerk[i] == 0 && o.snap[i] == 0);
    }
    CHECK_NEAR(o.yaw, 0.3 + 0.1 * t + 0.4 * sin(0.7 * t + 0.2), 1e-15);
    CHECK_NEAR(o.yaw_rate, 0.1 + 0.4 * 0.7 * cos(0.7 * t + 0.2), 1e-15);
    CHECK_NEAR(o.yaw_acc, -0.4 * 0.49 * sin(0.7 * t + 0.2), 1e-15);
    check_fd(&r, t, FD_H, 0.4, 2.0);
    /* no sine: a ramp with zero acceleration */
    r.seg[0].yaw_amp = 0;
    qa_reference_eval(&r, (qa_real)t, &o);
    CHECK_NEAR(o.yaw, 0.6, 1e-15);
    CHECK(o.yaw_rate == r.seg[0].yaw_rate && o.yaw_acc == 0);
}

/* §7's Lissajous x* = sin 0.3t, y* = sin 0.6t, z* = 1 + 0.5 sin 0.3t */
static void test_lissajous(void)
{
    qa_reference r = single(QA_REF_LISSAJOUS);
    static const double ts[] = {0.0, 5.0, 12.3, 39.9};
    int k;
    r.seg[0].amp[0] = QA_R(1.0); r.seg[0].freq[0] = QA_R(0.3);
    r.seg[0].amp[1] = QA_R(1.0); r.seg[0].freq[1] = QA_R(0.6);
    r.seg[0].amp[2] = QA_R(0.5); r.seg[0].freq[2] = QA_R(0.3); r.seg[0].offset[2] = QA_R(1.0);
    CHECK(qa_reference_check(&r) == QA_OK);
    for (k = 0; k < 4; k++) {
        qa_ref_sample o;
        double t = ts[k];
        qa_reference_eval(&r, (qa_real)t, &o);
        CHECK_NEAR(o.pos[0], sin(0.3 * t), 1e-15);
        CHECK_NEAR(o.pos[1], sin(0.6 * t), 1e-15);
        CHECK_NEAR(o.pos[2], 1.0 + 0.5 * sin(0.3 * t), 1e-15);
        CHECK_NEAR(o.vel[1], 0.6 * cos(0.6 * t), 1e-15);
        CHECK_NEAR(o.acc[0], -0.09 * sin(0.3 * t), 1e-15);
        CHECK_NEAR(o.acc[2], -0.5 * 0.09 * sin(0.3 * t), 1e-15);
        /* x⁽⁴⁾ = ω⁴ x for a pure sine: snap = ω⁴ (pos − offset) */
        CHECK_NEAR(o.snap[1], pow(0.6, 4) * o.pos[1], 1e-15);
        CHECK_NEAR(o.jerk[0], -pow(0.3, 3) * cos(0.3 * t), 1e-15);
        CHECK(o.yaw == 0 && o.yaw_rate == 0);
        check_fd(&r, t, FD_H, 1.0, 1.5);
    }
    /* phases shift the argument */
    r.seg[0].phase[0] = QA_R(1.0);
    {
        qa_ref_sample o;
        qa_reference_eval(&r, QA_R(2.0), &o);
        CHECK_NEAR(o.pos[0], sin(0.6 + 1.0), 1e-15);
    }
}

/* circle: on the circle of radius r about p0 at height p0_z, speed r ω, centripetal
 * acceleration −ω² (p − c), and the start angle phase0 */
static void test_circle(void)
{
    qa_reference r = single(QA_REF_CIRCLE);
    const double rad = 0.5, w = TWO_PI / 10.0;
    int k;
    r.seg[0].p0[0] = QA_R(0.2); r.seg[0].p0[1] = QA_R(-0.1); r.seg[0].p0[2] = QA_R(1.0);
    r.seg[0].radius = (qa_real)rad; r.seg[0].omega = (qa_real)w; r.seg[0].phase0 = QA_R(0.25);
    CHECK(qa_reference_check(&r) == QA_OK);
    for (k = 0; k < 7; k++) {
        qa_ref_sample o;
        double t = 1.3 * k, dx, dy;
        qa_reference_eval(&r, (qa_real)t, &o);
        dx = o.pos[0] - 0.2; dy = o.pos[1] + 0.1;
        CHECK_NEAR(sqrt(dx * dx + dy * dy), rad, 1e-15);
        CHECK_NEAR(atan2(dy, dx), atan2(sin(w * t + 0.25), cos(w * t + 0.25)), 1e-14);
        CHECK(o.pos[2] == QA_R(1.0) && o.vel[2] == 0 && o.acc[2] == 0);
        CHECK_NEAR(sqrt((double)o.vel[0] * o.vel[0] + (double)o.vel[1] * o.vel[1]), rad * w, 1e-15);
        CHECK_NEAR(dx * o.vel[0] + dy * o.vel[1], 0.0, 1e-15);          /* tangent */
        CHECK_NEAR(o.acc[0], -w * w * dx, 1e-15);
        CHECK_NEAR(o.acc[1], -w * w * dy, 1e-15);
        CHECK_NEAR(o.snap[0], w * w * w * w * dx, 1e-15);
        check_fd(&r, t, FD_H, rad * w * w * w, 1.5);
    }
}

/* spiral: onto the circle from its centre (radius0 = 0) and off it again. Every derivative
 * 0 at the start (a hold at the centre joins it smoothly), the circle's sample from τ =
 * duration on, the distance from the centre ρ = r β(τ/T) and the angle ω τ + φ0 between,
 * derivatives against central differences (over both kinks too), and a spiral off the
 * circle (radius0 = r, radius = 0) starting on the circle's sample. */
static void test_spiral(void)
{
    qa_reference r = single(QA_REF_SPIRAL), c = single(QA_REF_CIRCLE);
    const double rad = 0.5, w = TWO_PI / 10.0, T = 6.0;
    double b[5];
    qa_ref_sample o, oc;
    int i, k;
    r.seg[0].p0[0] = QA_R(0.2); r.seg[0].p0[1] = QA_R(-0.1); r.seg[0].p0[2] = QA_R(1.0);
    r.seg[0].radius = (qa_real)rad; r.seg[0].omega = (qa_real)w; r.seg[0].phase0 = QA_R(0.25);
    r.seg[0].duration = (qa_real)T;
    c.seg[0] = r.seg[0]; c.seg[0].kind = QA_REF_CIRCLE; c.seg[0].duration = 0;
    CHECK(qa_reference_check(&r) == QA_OK);
    qa_reference_eval(&r, QA_R(0.0), &o);
    for (i = 0; i < 3; i++) {
        CHECK(o.pos[i] == r.seg[0].p0[i]);
        CHECK(o.vel[i] == 0 && o.acc[i] == 0 && o.jerk[i] == 0 && o.snap[i] == 0);
    }
    for (k = 0; k < 4; k++) {
        double t = T + 2.1 * k;
        qa_reference_eval(&r, (qa_real)t, &o);
        qa_reference_eval(&c, (qa_real)t, &oc);
        for (i = 0; i < 3; i++) {
            CHECK_NEAR(o.pos[i], oc.pos[i], 1e-15); CHECK_NEAR(o.vel[i], oc.vel[i], 1e-15);
            CHECK_NEAR(o.acc[i], oc.acc[i], 1e-15); CHECK_NEAR(o.jerk[i], oc.jerk[i], 1e-15);
            CHECK_NEAR(o.snap[i], oc.snap[i], 1e-15);
        }
    }
    for (k = 1; k < 12; k++) {
        double t = k * T / 12.0, dx, dy;
        qa_reference_eval(&r, (qa_real)t, &o);
        beta_oracle(t / T, b);
        dx = o.pos[0] - 0.2; dy = o.pos[1] + 0.1;
        CHECK_NEAR(sqrt(dx * dx + dy * dy), rad * b[0], 1e-15);
        /* the angle to the rounding of a position ρ from the centre (β(1/12) ≈ 1e-4) */
        CHECK_NEAR(atan2(dy, dx), atan2(sin(w * t + 0.25), cos(w * t + 0.25)),
                   4.0 * (QA_TEST_SINGLE ? QA_TEST_U : 1.1e-16) / (rad * b[0]));
        /* radial speed ρ' = r β'/T, tangential ρ ω */
        CHECK_NEAR((dx * o.vel[0] + dy * o.vel[1]) / (rad * b[0]), rad * b[1] / T, 1e-14);
        CHECK_NEAR((dx * o.vel[1] - dy * o.vel[0]) / (rad * b[0]), rad * b[0] * w, 1e-14);
        CHECK(o.pos[2] == QA_R(1.0) && o.vel[2] == 0 && o.acc[2] == 0);
        /* |d⁵p| ≤ Σ C(5, j) |ρ^(5−j)| ω^j: |ρ^(m)| ≤ r·|β^(m)|max/T^m, |β⁽⁵⁾| < 2·10⁴ */
        check_fd(&r, t, FD_H, rad * (2e4 / pow(T, 5) + 5 * 60 / pow(T, 4) * w + 10 * 360 / pow(T, 3) * w * w +
                                     10 * 40 / (T * T) * pow(w, 3) + 5 * 3 / T * pow(w, 4) + pow(w, 5)), 1.5);
    }
    /* off the circle: starts on it, ends at the centre with every derivative 0 */
    r.seg[0].radius0 = (qa_real)rad; r.seg[0].radius = 0;
    CHECK(qa_reference_check(&r) == QA_OK);
    qa_reference_eval(&r, QA_R(0.0), &o);
    qa_reference_eval(&c, QA_R(0.0), &oc);
    for (i = 0; i < 3; i++) {
        CHECK_NEAR(o.pos[i], oc.pos[i], 1e-15); CHECK_NEAR(o.vel[i], oc.vel[i], 1e-15);
        CHECK_NEAR(o.acc[i], oc.acc[i], 1e-15); CHECK_NEAR(o.snap[i], oc.snap[i], 1e-15);
    }
    qa_reference_eval(&r, (qa_real)(T + 1.0), &o);
    CHECK_NEAR(o.pos[0], 0.2, 1e-15); CHECK_NEAR(o.pos[1], -0.1, 1e-15);
    for (i = 0; i < 3; i++) CHECK(o.vel[i] == 0 && o.acc[i] == 0 && o.jerk[i] == 0 && o.snap[i] == 0);
    /* refused: no duration, a negative start radius */
    r.seg[0].duration = 0; CHECK(qa_reference_check(&r) == QA_ERR_PARAM);
    r.seg[0].duration = (qa_real)T; r.seg[0].radius0 = QA_R(-0.1); CHECK(qa_reference_check(&r) == QA_ERR_PARAM);
    r.seg[0].radius0 = (qa_real)NAN; CHECK(qa_reference_check(&r) == QA_ERR_NONFINITE);
}

/* poly: p0 at τ = 0, p1 at τ = T, p0 + (p1 − p0) β(τ/T) between, derivatives scaled by
 * 1/T^k; held at p1 after T and at p0 before 0. */
static void test_poly(void)
{
    qa_reference r = single(QA_REF_POLY);
    const double T = 10.0, z0 = 0.05, z1 = 1.0;
    qa_ref_sample o;
    double b[5];
    int k;
    r.seg[0].p0[2] = (qa_real)z0; r.seg[0].p1[2] = (qa_real)z1;
    r.seg[0].p0[0] = QA_R(0.3); r.seg[0].p1[0] = QA_R(0.3);
    r.seg[0].duration = (qa_real)T;
    CHECK(qa_reference_check(&r) == QA_OK);
    qa_reference_eval(&r, QA_R(0.0), &o);
    CHECK(o.pos[2] == r.seg[0].p0[2] && o.vel[2] == 0 && o.acc[2] == 0 && o.jerk[2] == 0 && o.snap[2] == 0);
    /* p0 + (p1 − p0)·1: p1 to one rounding */
    qa_reference_eval(&r, (qa_real)T, &o);
    CHECK_NEAR(o.pos[2], z1, 1e-15);
    CHECK(o.vel[2] == 0 && o.snap[2] == 0);
    qa_reference_eval(&r, QA_R(25.0), &o);
    CHECK_NEAR(o.pos[2], z1, 1e-15);
    CHECK(o.vel[2] == 0);
    qa_reference_eval(&r, QA_R(-3.0), &o);
    CHECK(o.pos[2] == r.seg[0].p0[2] && o.vel[2] == 0);
    for (k = 1; k < 10; k++) {
        double t = k * T / 10.0, s = t / T;
        qa_reference_eval(&r, (qa_real)t, &o);
        beta_oracle(s, b);
        /* to 12 roundings of the power form's Σ|terms| (times 0.95 m / T^k) */
#define POLY_TOL(k, Tk) (12.0 * 1.1e-16 * beta_condition(s, k) / (Tk))
#define POLY_N(k, Tk) (12.0 * beta_condition(s, k) / (Tk))
        CHECK_NEAR_N(o.pos[2], z0 + (z1 - z0) * b[0], POLY_TOL(0, 1.0), POLY_N(0, 1.0));
        CHECK_NEAR_N(o.vel[2], (z1 - z0) * b[1] / T, POLY_TOL(1, T), POLY_N(1, T));
        CHECK_NEAR_N(o.acc[2], (z1 - z0) * b[2] / (T * T), POLY_TOL(2, T * T), POLY_N(2, T * T));
        CHECK_NEAR_N(o.jerk[2], (z1 - z0) * b[3] / (T * T * T), POLY_TOL(3, T * T * T), POLY_N(3, T * T * T));
        CHECK_NEAR_N(o.snap[2], (z1 - z0) * b[4] / (T * T * T * T), POLY_TOL(4, T * T * T * T), POLY_N(4, T * T * T * T));
#undef POLY_TOL
#undef POLY_N
        CHECK(o.pos[0] == QA_R(0.3) && o.vel[0] == 0);   /* p1 = p0 on x: no motion */
        /* the third derivatives of the differenced signals are 0.95 β^(k)/T^k, k = 3..7,
         * at most 0.87 (β⁽⁷⁾ ≤ 9.1e6); the power form's rounding is 12 Σ cond_k/T^k < 1e5 u.
         * In single precision that rounding (1e5 u/h) swamps any difference quotient:
         * the closed-form checks above stand for it there. */
        if (!QA_TEST_SINGLE) check_fd(&r, t, 1e-3, 1.0, 1e5);
    }
    /* the §8 rise peaks at 0.95 · 2.6018 / 10 = 0.247 m/s */
    qa_reference_eval(&r, (qa_real)(T * 4.0 / 9.0), &o);
    CHECK_NEAR(o.vel[2], 0.95 * 1260.0 * pow(4.0 / 9.0, 4) * pow(5.0 / 9.0, 5) / T, 1e-14);
}

/* §8 timeline: rise 0–10 s (0.05 → 1 m), hover 10–20, circle 20–30 (r 0.5, ω 2π/10),
 * hover 30–40, descent 40–50; each segment active on [t_begin, next t_begin). */
static qa_reference flight_timeline(void)
{
    qa_reference r;
    int i;
    memset(&r, 0, sizeof r);
    r.count = 5;
    for (i = 0; i < 5; i++) { r.seg[i].t_begin = (qa_real)(10.0 * i); r.seg[i].p0[2] = QA_R(1.0); }
    r.seg[0].kind = QA_REF_POLY; r.seg[0].p0[2] = QA_R(0.05); r.seg[0].p1[2] = QA_R(1.0); r.seg[0].duration = QA_R(10.0);
    r.seg[1].kind = QA_REF_HOLD;
    r.seg[2].kind = QA_REF_CIRCLE; r.seg[2].radius = QA_R(0.5); r.seg[2].omega = (qa_real)(TWO_PI / 10.0);
    r.seg[3].kind = QA_REF_HOLD;
    r.seg[4].kind = QA_REF_POLY; r.seg[4].p1[2] = QA_R(0.05); r.seg[4].duration = QA_R(10.0);
    return r;
}

static void test_segment_switching(void)
{
    qa_reference r = flight_timeline();
    qa_ref_sample a, b;
    const double eps = QA_TEST_SINGLE ? 1e-5 : 1e-9;
    CHECK(qa_reference_check(&r) == QA_OK);
    /* before the first t_begin: the first segment, at its start */
    qa_reference_eval(&r, QA_R(-5.0), &a);
    CHECK(a.pos[2] == QA_R(0.05));
    /* t = 10: the hold is active at its own t_begin; the rise ends there: continuous */
    qa_reference_eval(&r, (qa_real)(10.0 - eps), &a);
    qa_reference_eval(&r, QA_R(10.0), &b);
    CHECK(b.pos[2] == QA_R(1.0) && b.vel[2] == 0);
    CHECK_NEAR_N(a.pos[2], 1.0, 1e-12, 12.0 * 0.95 * beta_condition(1.0, 0));
    /* t = 20: the circle begins at (r, 0, 1): the reference jumps 0.5 m in x off the centre
     * and its velocity jumps to r ω in y (the paper's error peak at t ≈ 20 s) */
    qa_reference_eval(&r, (qa_real)(20.0 - eps), &a);
    qa_reference_eval(&r, QA_R(20.0), &b);
    CHECK(a.pos[0] == 0 && a.vel[1] == 0);
    CHECK_NEAR(b.pos[0], 0.5, 1e-15);
    CHECK_NEAR(b.pos[1], 0.0, 1e-15);
    CHECK_NEAR(b.vel[1], 0.5 * TWO_PI / 10.0, 1e-15);
    CHECK_NEAR(b.acc[0], -0.5 * (TWO_PI / 10.0) * (TWO_PI / 10.0), 1e-15);
    /* one full turn later, back at (r, 0) with the circle's local time 10 − ε */
    qa_reference_eval(&r, (qa_real)(30.0 - eps), &a);
    CHECK_NEAR_N(a.pos[0], 0.5, 1e-8, 64);
    CHECK_NEAR_N(a.pos[1], 0.0, 1e-8, 64);
    qa_reference_eval(&r, QA_R(30.0), &b);
    CHECK(b.pos[0] == 0 && b.pos[1] == 0 && b.pos[2] == QA_R(1.0));
    /* descent: local time t − 40, ends at 0.05 m and stays there */
    qa_reference_eval(&r, QA_R(45.0), &a);
    CHECK_NEAR(a.pos[2], 1.0 + (0.05 - 1.0) * 319.0 / 512.0, 1e-14);
    qa_reference_eval(&r, QA_R(80.0), &a);
    CHECK_NEAR(a.pos[2], 0.05, 1e-15);
    CHECK(a.vel[2] == 0);
    /* the segment at t = 45 uses local time 5: same as a lone descent segment at 5 */
    {
        qa_reference one = single(QA_REF_POLY);
        one.seg[0] = r.seg[4];
        one.seg[0].t_begin = 0;
        qa_reference_eval(&one, QA_R(5.0), &b);
        qa_reference_eval(&r, QA_R(45.0), &a);
        CHECK(a.pos[2] == b.pos[2] && a.vel[2] == b.vel[2] && a.snap[2] == b.snap[2]);
    }
    /* a non-finite time evaluates at t = 0 */
    qa_reference_eval(&r, (qa_real)NAN, &a);
    CHECK(a.pos[2] == QA_R(0.05));
    /* count 0: the zero hold, never garbage */
    r.count = 0;
    qa_reference_eval(&r, QA_R(3.0), &a);
    CHECK(a.pos[0] == 0 && a.pos[2] == 0 && a.vel[2] == 0 && a.yaw == 0);
}

static void test_check(void)
{
    qa_reference r = flight_timeline();
    CHECK(qa_reference_check(NULL) == QA_ERR_NULL);
    r.count = 0; CHECK(qa_reference_check(&r) == QA_ERR_PARAM);
    r.count = QA_REF_MAX_SEGMENTS + 1; CHECK(qa_reference_check(&r) == QA_ERR_PARAM);
    r = flight_timeline(); r.seg[3].kind = 5; CHECK(qa_reference_check(&r) == QA_ERR_METHOD);
    r = flight_timeline(); r.seg[2].omega = (qa_real)NAN; CHECK(qa_reference_check(&r) == QA_ERR_NONFINITE);
    r = flight_timeline(); r.seg[1].yaw_phase = (qa_real)INFINITY; CHECK(qa_reference_check(&r) == QA_ERR_NONFINITE);
    r = flight_timeline(); r.seg[0].duration = 0; CHECK(qa_reference_check(&r) == QA_ERR_PARAM);
    r = flight_timeline(); r.seg[2].radius = QA_R(-0.5); CHECK(qa_reference_check(&r) == QA_ERR_PARAM);
    r = flight_timeline(); r.seg[3].t_begin = QA_R(15.0); CHECK(qa_reference_check(&r) == QA_ERR_PARAM);
    /* a hold's duration is not used: 0 is fine there */
    r = flight_timeline(); r.seg[1].duration = 0; CHECK(qa_reference_check(&r) == QA_OK);
}

int main(void)
{
    test_smooth_step();
    test_hold_and_yaw();
    test_lissajous();
    test_circle();
    test_spiral();
    test_poly();
    test_segment_switching();
    test_check();
    TEST_MAIN_END();
}
