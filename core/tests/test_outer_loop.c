/* Tests of the outer ADRC position loop (outer_loop.c) closed on the plant it is designed
 * for, the ultra-local model (15) per axis, q̈ = u + ξ, sampled exactly (zero-order hold):
 * observer error poles against exp(s_i Ts), convergence of ξ̂ to a constant disturbance
 * with exactly those poles, hover at F = m g, reference steps against s² + k1 s + k0, the
 * heading loop's wrap and clamp, missing samples, and the options of qa_outer_params
 * (estimator form, observer input, inner-loop lag). */
#include <string.h>
#include "quadadrc/outer_loop.h"
#include "qa_test.h"

#define TS 0.005
#define MASS 0.45
/* observer design (10): (s + p)(s² + 2ζωn s + ωn²) with distinct poles, −20 and
 * −21 ± 21.42i rad/s: far from the control poles (−3, −3) and (−1.5, −1.5) */
#define ZETA 0.7
#define WN 30.0
#define POLE 20.0

static qa_outer_params params(int method, int form)
{
    qa_outer_params p;
    int i;
    memset(&p, 0, sizeof p);
    p.period_s = (qa_real)TS;
    p.observer_method = method;
    for (i = 0; i < 3; i++) {
        p.obs[i].r = 1;
        (void)qa_gpio_gains_hurwitz(1, (qa_real)ZETA, (qa_real)WN, (qa_real)POLE, p.obs[i].lambda);
    }
    p.z.mass_kg = (qa_real)MASS; p.z.k0z = QA_R(9.0); p.z.k1z = QA_R(6.0);
    p.z.thrust_min_n = QA_R(0.0); p.z.thrust_max_n = QA_R(15.0); p.z.tilt_cos_min = QA_R(0.5);
    p.xy.k0[0] = p.xy.k0[1] = QA_R(2.25); p.xy.k1[0] = p.xy.k1[1] = QA_R(3.0);
    p.xy.angle_max_rad = QA_R(0.6); p.xy.u_z_min = QA_R(1.0);
    p.k_psi = QA_R(2.0); p.yaw_rate_max = QA_R(3.0);
    p.g = QA_G;
    p.estimator_form = form;
    p.observer_input = QA_OBS_INPUT_COMMANDED;
    p.inner_lag_s = 0;
    return p;
}

static qa_ref_sample hold(double x, double y, double z, double yaw)
{
    qa_ref_sample r;
    memset(&r, 0, sizeof r);
    r.pos[0] = (qa_real)x; r.pos[1] = (qa_real)y; r.pos[2] = (qa_real)z; r.yaw = (qa_real)yaw;
    return r;
}

/* the plant (15): q̈ = u + ξ per axis, u held over Ts, integrated exactly */
typedef struct { double pos[3], vel[3], xi[3], psi; } point_mass;

static void pm_pose(const point_mass *m, qa_real pose[6])
{
    int i;
    for (i = 0; i < 3; i++) pose[i] = (qa_real)m->pos[i];
    pose[3] = (qa_real)m->psi; pose[4] = 0; pose[5] = 0;
}

static void pm_step(point_mass *m, const qa_real u[3])
{
    int i;
    for (i = 0; i < 3; i++) {
        double a = (double)u[i] + m->xi[i];
        m->pos[i] += m->vel[i] * TS + 0.5 * a * TS * TS;
        m->vel[i] += a * TS;
    }
}

/* Π (z − μ_i) with μ = the discrete image of the designed poles under each method:
 * exp(s T) (ZOH, sampled), 1 + sT (Euler), 1 + h + h²/2 + h³/6 + h⁴/24 with h = sT (RK4) */
static void mu_of(int method, double re, double im, double *mre, double *mim)
{
    double hr = re * TS, hi = im * TS;
    if (method == QA_DISC_EULER) { *mre = 1 + hr; *mim = hi; }
    else if (method == QA_DISC_RK4) {
        /* Horner: 1 + h(1 + h/2 (1 + h/3 (1 + h/4))) in complex arithmetic */
        double ar = 1 + hr / 4, ai = hi / 4, br, bi, k;
        for (k = 3; k >= 1; k--) {
            br = 1 + (hr * ar - hi * ai) / k; bi = (hr * ai + hi * ar) / k;
            ar = br; ai = bi;
        }
        *mre = ar; *mim = ai;
    } else { *mre = exp(hr) * cos(hi); *mim = exp(hr) * sin(hi); }
}

static void designed_charpoly(int method, double c[4])
{
    double ar, ai, br, bi, m2;
    mu_of(method, -POLE, 0.0, &ar, &ai);
    mu_of(method, -ZETA * WN, WN * sqrt(1 - ZETA * ZETA), &br, &bi);
    m2 = br * br + bi * bi;
    /* (z − a)(z² − 2 Re b z + |b|²) */
    c[3] = 1;
    c[2] = -2 * br - ar;
    c[1] = m2 + 2 * br * ar;
    c[0] = -ar * m2;
}

/* In single precision the observer's fixed point is off by its rounding amplified by the
 * DC gain of the error recursion, 1 / Π (1 − |μ_i|) ≈ 1000 here (|μ| = e^(−0.1)): the
 * number of roundings a steady estimate carries. */
static double dc_gain(void)
{
    double a = exp(-POLE * TS), b = exp(-ZETA * WN * TS);
    return 1.0 / ((1 - a) * (1 - b) * (1 - b));
}

static void test_check_and_init(void)
{
    qa_outer_params p = params(QA_DISC_SAMPLED, QA_FORM_PREDICTOR);
    qa_outer c;
    qa_real pos[3] = {QA_R(0.1), QA_R(-0.2), QA_R(1.0)}, vel[3] = {QA_R(0.5), QA_R(0.0), QA_R(-0.1)};
    int i;
    CHECK(qa_outer_check(&p) == QA_OK);
    CHECK(qa_outer_check(NULL) == QA_ERR_NULL);
    p.period_s = 0; CHECK(qa_outer_check(&p) == QA_ERR_DT); p = params(QA_DISC_SAMPLED, 0);
    p.k_psi = (qa_real)NAN; CHECK(qa_outer_check(&p) == QA_ERR_NONFINITE); p = params(QA_DISC_SAMPLED, 0);
    p.yaw_rate_max = QA_R(-1.0); CHECK(qa_outer_check(&p) == QA_ERR_PARAM); p = params(QA_DISC_SAMPLED, 0);
    p.estimator_form = 2; CHECK(qa_outer_check(&p) == QA_ERR_METHOD); p = params(QA_DISC_SAMPLED, 0);
    p.observer_input = -1; CHECK(qa_outer_check(&p) == QA_ERR_METHOD); p = params(QA_DISC_SAMPLED, 0);
    p.inner_lag_s = (qa_real)INFINITY; CHECK(qa_outer_check(&p) == QA_ERR_NONFINITE); p = params(QA_DISC_SAMPLED, 0);
    p.inner_lag_s = QA_R(-0.01); CHECK(qa_outer_check(&p) == QA_ERR_PARAM); p = params(QA_DISC_SAMPLED, 0);
    p.obs[1].r = 0; CHECK(qa_outer_check(&p) == QA_ERR_ORDER); p = params(QA_DISC_SAMPLED, 0);
    p.observer_method = 9; CHECK(qa_outer_check(&p) == QA_ERR_METHOD); p = params(QA_DISC_SAMPLED, 0);
    p.z.k1z = 0; CHECK(qa_outer_check(&p) == QA_ERR_NOT_HURWITZ); p = params(QA_DISC_SAMPLED, 0);
    p.xy.u_z_min = 0; CHECK(qa_outer_check(&p) == QA_ERR_PARAM); p = params(QA_DISC_SAMPLED, 0);
    /* Euler at ωn Ts = 0.15 is stable; at 100 ms, |1 + s Ts| = 2.4 for the complex pair */
    p.observer_method = QA_DISC_EULER; p.period_s = QA_R(0.1);
    CHECK(qa_outer_check(&p) == QA_ERR_UNSTABLE);
    p = params(QA_DISC_SAMPLED, 0);
    CHECK(qa_outer_init(&c, &p, pos, vel) == QA_OK);
    for (i = 0; i < 3; i++) {
        CHECK(c.obs[i].x[0] == pos[i] && c.obs[i].x[1] == vel[i]);
        CHECK(c.obs[i].x[2] == (i == 2 ? -QA_G : 0));
    }
    CHECK(qa_outer_init(&c, &p, NULL, NULL) == QA_OK);
    CHECK(c.obs[0].x[0] == 0 && c.obs[2].x[1] == 0 && c.obs[2].x[2] == -QA_G);
    CHECK(qa_outer_init(NULL, &p, pos, vel) == QA_ERR_NULL);
    p.period_s = QA_R(-1.0);
    CHECK(qa_outer_init(&c, &p, pos, vel) == QA_ERR_DT);
}

/* the error polynomial of each of the loop's observers is Π (z − μ_i) of the design */
static void test_observer_poles(void)
{
    int method, i, k;
    for (method = 0; method < 4; method++) {
        qa_outer_params p = params(method, QA_FORM_PREDICTOR);
        qa_outer c;
        double want[4];
        CHECK(qa_outer_init(&c, &p, NULL, NULL) == QA_OK);
        designed_charpoly(method, want);
        for (i = 0; i < 3; i++) {
            qa_real got[QA_GPIO_MAX_N + 1];
            CHECK(qa_gpio_error_charpoly(&c.obs[i], got) == QA_OK);
            /* a 3 × 3 characteristic polynomial: about n³ roundings per coefficient, times
             * 2^squarings for the matrix exponential of ZOH and sampled (see test_gpio) */
            for (k = 0; k <= 3; k++)
                CHECK_NEAR_N(got[k], want[k], 1e-10, 27.0 * 3.0 * (method >= QA_DISC_ZOH ? 4.0 : 1.0));
        }
    }
}

/* Constant disturbance ξ = (0.3, −0.2, −g + 0.5) that the observers start ignorant of:
 * closed on (15), the loop holds the reference, ξ̂ → ξ, and (sampled design, the exact
 * model of the plant) the error sequence ε_k = ξ − ξ̂_k obeys the designed recurrence
 *   ε_{k+3} + c2 ε_{k+2} + c1 ε_{k+1} + c0 ε_k = 0,  Σ c_i z^i = Π (z − exp(s_i Ts)),
 * for the predicted estimate and for the current one (a linear map of the same error). */
static void test_constant_disturbance(void)
{
    int form, method;
    double c[4];
    designed_charpoly(QA_DISC_SAMPLED, c);
    for (form = 0; form < 2; form++) {
        for (method = 0; method < 4; method++) {
            qa_outer_params p = params(method, form);
            qa_outer ol;
            point_mass m;
            qa_ref_sample r = hold(0.0, 0.0, 1.0, 0.0);
            double eps[3][4] = {{0}}, max_res = 0, max_eps = 0, xi_err = 0, pos_err = 0;
            int k, i;
            memset(&m, 0, sizeof m);
            m.pos[2] = 1.0;
            m.xi[0] = 0.3; m.xi[1] = -0.2; m.xi[2] = -9.81 + 0.5;
            CHECK(qa_outer_init(&ol, &p, NULL, NULL) == QA_OK);
            ol.obs[2].x[0] = QA_R(1.0);
            for (k = 0; k < 2400; k++) {   /* 12 s: the x–y loop's double pole −1.5 settles */
                qa_real pose[6];
                qa_outer_output o;
                pm_pose(&m, pose);
                qa_outer_step(&ol, pose, 1, &r, &o);
                for (i = 0; i < 3; i++) {
                    double e = m.xi[i] - (double)o.xi_hat[i];
                    eps[i][0] = eps[i][1]; eps[i][1] = eps[i][2]; eps[i][2] = eps[i][3]; eps[i][3] = e;
                    if (fabs(e) > max_eps) max_eps = fabs(e);
                    if (k >= 3 && method == QA_DISC_SAMPLED) {
                        double res = eps[i][3] + c[2] * eps[i][2] + c[1] * eps[i][1] + c[0] * eps[i][0];
                        if (fabs(res) > max_res) max_res = fabs(res);
                    }
                    if (k == 2399) {
                        if (fabs(e) > xi_err) xi_err = fabs(e);
                        if (fabs(m.pos[i] - (double)r.pos[i]) > pos_err) pos_err = fabs(m.pos[i] - (double)r.pos[i]);
                    }
                }
                pm_step(&m, o.u);
            }
            printf("constant disturbance, form %d method %d: |xi err| %.3g -> %.3g, |pos err| %.3g, recurrence residual %.3g\n",
                   form, method, max_eps, xi_err, pos_err, max_res);
            /* at rest every discretization is unbiased; in single precision the fixed point
             * carries dc_gain roundings of |ξz| ≈ 10 (the position, that over k0 = 2.25).
             * The ZOH design in float is not held to it: its matrix exponential squares
             * 9 times (2^9 more rounding, see test_gpio), reported by the print above. */
            if (QA_TEST_SINGLE && method == QA_DISC_ZOH) {
                CHECK(xi_err < 1e-2 && pos_err < 1e-2);
            } else {
                /* what is left of the transient: the slowest closed-loop mode
                 * (1 + a t) e^(−a t), a = 1.5, at 12 s is 2.9e-7 per metre of excursion */
                const double left = (1 + 1.5 * 12.0) * exp(-1.5 * 12.0);
                CHECK_NEAR_N(xi_err, 0.0, left, 4.0 * dc_gain() * 10.0);
                CHECK_NEAR_N(pos_err, 0.0, left, 4.0 * dc_gain() * 10.0 / 2.25);
            }
            if (method == QA_DISC_SAMPLED) {
                CHECK(max_eps >= 0.49);          /* ξz starts 0.5 off: the check is not vacuous */
                /* the residual is rounding: the observer's and this plant's, on |x̂3| ≈ 10 */
                CHECK_NEAR_N(max_res, 0.0, 1e-12, 64.0 * 10.0);
            }
        }
    }
}

/* Hover at the reference with ξz = −g exactly known: F = m g at every sample, level, and
 * the estimates never move. */
static void test_hover_thrust(void)
{
    int form;
    for (form = 0; form < 2; form++) {
        qa_outer_params p = params(QA_DISC_SAMPLED, form);
        qa_outer ol;
        point_mass m;
        qa_ref_sample r = hold(0.5, -0.5, 1.0, 0.3);
        double max_df = 0, max_ang = 0, max_move = 0;
        int k;
        memset(&m, 0, sizeof m);
        m.pos[0] = 0.5; m.pos[1] = -0.5; m.pos[2] = 1.0; m.psi = 0.3; m.xi[2] = -9.81;
        CHECK(qa_outer_init(&ol, &p, r.pos, NULL) == QA_OK);
        for (k = 0; k < 400; k++) {
            qa_real pose[6];
            qa_outer_output o;
            pm_pose(&m, pose);
            qa_outer_step(&ol, pose, 1, &r, &o);
            if (k == 0) CHECK(o.thrust_n == p.z.mass_kg * QA_G);  /* exact estimates: (12) is m g */
            if (fabs((double)o.thrust_n - MASS * 9.81) > max_df) max_df = fabs((double)o.thrust_n - MASS * 9.81);
            if (fabs((double)o.theta_ref) + fabs((double)o.phi_ref) > max_ang) max_ang = fabs((double)o.theta_ref) + fabs((double)o.phi_ref);
            if (fabs(m.pos[2] - 1.0) > max_move) max_move = fabs(m.pos[2] - 1.0);
            CHECK(o.sat_thrust == 0 && o.sat_angle == 0);
            pm_step(&m, o.u);
        }
        printf("hover, form %d: max |F - m g| %.3g N, max |angles| %.3g, max |z - z*| %.3g\n", form, max_df, max_ang, max_move);
        /* F − m g = m δξ̂z: dc_gain roundings of g (see dc_gain) */
        CHECK_NEAR_N(max_df / (MASS * 9.81), 0.0, 1e-12, 4.0 * dc_gain());
        CHECK_NEAR_N(max_ang, 0.0, 1e-12, 400.0);
        CHECK_NEAR_N(max_move, 0.0, 1e-12, 4.0 * dc_gain() / 9.0);
    }
}

/* Reference steps (z: 1 → 1.1 m; x: 0 → 0.2 m at heading 0.7 rad) with exact initial
 * estimates: the sampled observer's error is zero and stays zero, so the loop is the ZOH
 * state feedback of s² + k1 s + k0, and the error follows the continuous
 *   e(t) = e0 (1 + a t) e^(−a t),  a = k1/2 (double root: k1² = 4 k0)
 * to O(Ts): |e − e_cont| ≤ k1 Ts/2 · max|ė| (the hold delays the damping by Ts/2). y, not
 * commanded, stays put. The 2 % settling time matches the continuous one. */
static double settle_time_cont(double a)
{
    /* (1 + a t) e^(−a t) = 0.02 by bisection on [1/a, 20/a] (the function decreases there) */
    double lo = 1.0 / a, hi = 20.0 / a;
    int it;
    for (it = 0; it < 100; it++) {
        double mid = 0.5 * (lo + hi);
        if ((1 + a * mid) * exp(-a * mid) > 0.02) lo = mid; else hi = mid;
    }
    return 0.5 * (lo + hi);
}

static void test_reference_step(void)
{
    int form;
    for (form = 0; form < 2; form++) {
        qa_outer_params p = params(QA_DISC_SAMPLED, form);
        qa_outer ol;
        point_mass m;
        qa_ref_sample r = hold(0.2, 0.0, 1.1, 0.7);
        qa_real pos0[3] = {QA_R(0.0), QA_R(0.0), QA_R(1.0)};
        const double az = 3.0, ax = 1.5, ez0 = -0.1, ex0 = -0.2;
        double dev_z = 0, dev_x = 0, dev_y = 0, last_z = 0, last_x = 0;
        int k;
        memset(&m, 0, sizeof m);
        m.pos[2] = 1.0; m.psi = 0.7; m.xi[2] = -9.81;
        CHECK(qa_outer_init(&ol, &p, pos0, NULL) == QA_OK);
        for (k = 0; k <= 1600; k++) {   /* 8 s */
            qa_real pose[6];
            qa_outer_output o;
            double t = k * TS, ez = m.pos[2] - 1.1, ex = m.pos[0] - 0.2;
            double cz = ez0 * (1 + az * t) * exp(-az * t), cx = ex0 * (1 + ax * t) * exp(-ax * t);
            if (fabs(ez - cz) > dev_z) dev_z = fabs(ez - cz);
            if (fabs(ex - cx) > dev_x) dev_x = fabs(ex - cx);
            if (fabs(m.pos[1]) > dev_y) dev_y = fabs(m.pos[1]);
            if (fabs(ez) > 0.02 * fabs(ez0)) last_z = t;
            if (fabs(ex) > 0.02 * fabs(ex0)) last_x = t;
            pm_pose(&m, pose);
            qa_outer_step(&ol, pose, 1, &r, &o);
            CHECK(o.sat_angle == 0 && o.sat_thrust == 0);
            pm_step(&m, o.u);
        }
        printf("reference step, form %d: max |e - e_cont| z %.3g x %.3g, |y| %.3g; 2%% settling z %.3f s (cont %.3f) x %.3f s (cont %.3f)\n",
               form, dev_z, dev_x, dev_y, last_z, settle_time_cont(az), last_x, settle_time_cont(ax));
        /* max|ė| = |e0| a² t e^(−a t) at t = 1/a: |e0| a / e */
        CHECK(dev_z < 6.0 * TS / 2 * 0.1 * az / exp(1.0) + qa_test_tol(0.0, 1600.0, 1.0));
        CHECK(dev_x < 3.0 * TS / 2 * 0.2 * ax / exp(1.0) + qa_test_tol(0.0, 1600.0, 1.0));
        CHECK_NEAR_N(dev_y, 0.0, 1e-12, 1600.0);
        CHECK_NEAR(last_z, settle_time_cont(az), 0.03 * settle_time_cont(az));
        CHECK_NEAR(last_x, settle_time_cont(ax), 0.03 * settle_time_cont(ax));
    }
}

/* ψ̇* = clamp(k_psi wrap(ψ* − ψ) + ψ̇*_ref, ±yaw_rate_max); psi_ref is the reference's yaw */
static void test_heading_loop(void)
{
    qa_outer_params p = params(QA_DISC_SAMPLED, QA_FORM_PREDICTOR);
    qa_outer ol;
    qa_outer_output o;
    qa_real pose[6] = {0, 0, QA_R(1.0), 0, 0, 0};
    qa_ref_sample r = hold(0.0, 0.0, 1.0, 0.0);
    CHECK(qa_outer_init(&ol, &p, pose, NULL) == QA_OK);
    /* ψ* = 3, ψ = −3: the short way is −(2π − 6) = −0.283 rad, not +6 */
    r.yaw = QA_R(3.0); pose[3] = QA_R(-3.0);
    qa_outer_step(&ol, pose, 1, &r, &o);
    CHECK_NEAR(o.yaw_rate_cmd, 2.0 * (6.0 - 6.283185307179586), 1e-12);
    CHECK(o.psi_ref == r.yaw);
    /* and the other way round */
    r.yaw = QA_R(-3.0); pose[3] = QA_R(3.0);
    qa_outer_step(&ol, pose, 1, &r, &o);
    CHECK_NEAR(o.yaw_rate_cmd, -2.0 * (6.0 - 6.283185307179586), 1e-12);
    /* small error plus the reference's feed-forward rate */
    r.yaw = QA_R(0.2); r.yaw_rate = QA_R(0.5); pose[3] = QA_R(0.1);
    qa_outer_step(&ol, pose, 1, &r, &o);
    CHECK_NEAR(o.yaw_rate_cmd, 2.0 * 0.1 + 0.5, 1e-12);
    /* clamp: 2 · 1.5 + 0.5 = 3.5 > 3, and −3.5 < −3 */
    r.yaw = QA_R(1.6); r.yaw_rate = QA_R(0.5); pose[3] = QA_R(0.1);
    qa_outer_step(&ol, pose, 1, &r, &o);
    CHECK(o.yaw_rate_cmd == p.yaw_rate_max);
    r.yaw = QA_R(-1.4); r.yaw_rate = QA_R(-0.5);
    qa_outer_step(&ol, pose, 1, &r, &o);
    CHECK(o.yaw_rate_cmd == -p.yaw_rate_max);
    /* non-finite feed-forward rate is ignored; a non-finite measured yaw counts as 0 */
    r.yaw = QA_R(0.3); r.yaw_rate = (qa_real)NAN; pose[3] = (qa_real)NAN;
    qa_outer_step(&ol, pose, 1, &r, &o);
    CHECK_NEAR(o.yaw_rate_cmd, 0.6, 1e-12);
}

/* fresh = 0: the observers predict without the measurement (qa_gpio_step with y = NaN,
 * which differs from a correction with the pose), and the current form then uses the
 * prediction itself. */
static void test_missing_sample(void)
{
    int form;
    for (form = 0; form < 2; form++) {
        qa_outer_params p = params(QA_DISC_SAMPLED, form);
        qa_outer a, b;
        qa_outer_output oa, ob;
        qa_ref_sample r = hold(0.1, 0.0, 1.0, 0.0);
        qa_real pose[6] = {QA_R(0.02), QA_R(-0.01), QA_R(0.98), 0, 0, 0};
        qa_real garbage[6] = {QA_R(1e3), QA_R(-1e3), QA_R(1e3), 0, 0, 0};
        int i;
        CHECK(qa_outer_init(&a, &p, pose, NULL) == QA_OK);
        b = a;
        qa_outer_step(&a, pose, 0, &r, &oa);
        for (i = 0; i < 3; i++) {
            qa_gpio pred = b.obs[i], corr = b.obs[i];
            int j, same_pred = 1, same_corr = 1;
            qa_gpio_step(&pred, (qa_real)NAN, oa.u[i]);
            qa_gpio_step(&corr, garbage[i], oa.u[i]);
            for (j = 0; j < 3; j++) {
                same_pred &= a.obs[i].x[j] == pred.x[j];
                same_corr &= a.obs[i].x[j] == corr.x[j];
            }
            CHECK(same_pred && !same_corr);
            CHECK(oa.pos_hat[i] == pose[i]);   /* the estimate before this step: no correction */
        }
        (void)ob;
        /* with the measurement, the current form's estimate moves towards it; the
         * predictor's does not (it is x̂[k|k−1]) */
        b = a;
        qa_outer_step(&b, garbage, 1, &r, &ob);
        if (form == QA_FORM_CURRENT) CHECK(ob.pos_hat[0] > a.obs[0].x[0] + 1.0);
        else CHECK(ob.pos_hat[0] == a.obs[0].x[0]);
    }
}

/* observer_input = attitude: the x–y observers are fed (13) at the measured attitude with
 * the applied u_z, not the commanded accelerations. */
static void test_attitude_input(void)
{
    qa_outer_params p = params(QA_DISC_SAMPLED, QA_FORM_PREDICTOR);
    qa_outer ol;
    qa_outer_output o;
    qa_real pose[6] = {QA_R(0.0), QA_R(0.0), QA_R(1.0), QA_R(0.4), QA_R(0.05), QA_R(-0.03)};
    qa_ref_sample r = hold(0.3, -0.2, 1.0, 0.4);
    qa_real ux, uy, uc[2];
    p.observer_input = QA_OBS_INPUT_ATTITUDE;
    CHECK(qa_outer_init(&ol, &p, pose, NULL) == QA_OK);
    qa_outer_step(&ol, pose, 1, &r, &o);
    qa_xy_accel_from_angles(pose[4], pose[5], pose[3], o.u[2], &ux, &uy);
    CHECK_NEAR(o.u[0], ux, 1e-14);
    CHECK_NEAR(o.u[1], uy, 1e-14);
    /* (the commanded ones differ: they are (13) at θ*, φ*) */
    qa_xy_accel_from_angles(o.theta_ref, o.phi_ref, pose[3], o.u[2], &uc[0], &uc[1]);
    CHECK(fabs((double)uc[0] - (double)ux) > 0.1);
    /* the z observer's input is (cθcφ/m) F at the measured attitude */
    CHECK_NEAR(o.u[2], cos((double)pose[4]) * cos((double)pose[5]) * o.thrust_n / MASS, 1e-13);
}

/* inner_lag_s = τ > 0 with commanded input: the observers are fed the mean over the period
 * of a first-order response to the commanded accelerations, starting from 0:
 *   u_model = α u_cmd, fed ½ α u_cmd, α = 1 − exp(−Ts/τ), on the first step. */
static void test_inner_lag_model(void)
{
    qa_outer_params p = params(QA_DISC_SAMPLED, QA_FORM_PREDICTOR);
    qa_outer ol;
    qa_outer_output o;
    qa_real pose[6] = {0, 0, QA_R(1.0), QA_R(0.2), 0, 0};
    qa_ref_sample r = hold(0.3, -0.2, 1.0, 0.2);
    qa_real uc[2];
    const double tau = 0.05, alpha = 1.0 - exp(-TS / tau);
    p.inner_lag_s = (qa_real)tau;
    CHECK(qa_outer_check(&p) == QA_OK);
    CHECK(qa_outer_init(&ol, &p, pose, NULL) == QA_OK);
    qa_outer_step(&ol, pose, 1, &r, &o);
    qa_xy_accel_from_angles(o.theta_ref, o.phi_ref, pose[3], o.u[2], &uc[0], &uc[1]);
    CHECK_NEAR(ol.u_model[0], alpha * uc[0], 1e-13);
    CHECK_NEAR(o.u[0], 0.5 * alpha * uc[0], 1e-13);
    CHECK_NEAR(o.u[1], 0.5 * alpha * uc[1], 1e-13);
    /* the lead: at rest with exact estimates and no jerk, u̇ = −k0 (v̂ − v*) − k1 (â − a*) = 0
     * at the first step (â = u_model + ξ̂ = 0), so the law is unchanged by τ */
    {
        qa_outer_params q = params(QA_DISC_SAMPLED, QA_FORM_PREDICTOR);
        qa_outer ref_ol;
        qa_outer_output ro;
        CHECK(qa_outer_init(&ref_ol, &q, pose, NULL) == QA_OK);
        qa_outer_step(&ref_ol, pose, 1, &r, &ro);
        CHECK(ro.theta_ref == o.theta_ref && ro.phi_ref == o.phi_ref && ro.thrust_n == o.thrust_n);
    }
    /* a jerk reference j* leads the acceleration by τ j*: with ψ = 0 and θ*, φ* small,
     * u_x grows by τ j_x exactly (the law is linear in a*) */
    {
        qa_outer_params q = params(QA_DISC_SAMPLED, QA_FORM_PREDICTOR);
        qa_outer l0, l1;
        qa_outer_output o0, o1;
        qa_real ux0, uy0, ux1, uy1;
        qa_real lvl[6] = {0, 0, QA_R(1.0), 0, 0, 0};
        qa_ref_sample rj = hold(0.0, 0.0, 1.0, 0.0);
        rj.jerk[0] = QA_R(0.4);
        CHECK(qa_outer_init(&l0, &q, lvl, NULL) == QA_OK);
        q.inner_lag_s = (qa_real)tau;
        CHECK(qa_outer_init(&l1, &q, lvl, NULL) == QA_OK);
        qa_outer_step(&l0, lvl, 1, &rj, &o0);
        qa_outer_step(&l1, lvl, 1, &rj, &o1);
        qa_xy_accel_from_angles(o0.theta_ref, o0.phi_ref, 0, o0.u[2], &ux0, &uy0);
        qa_xy_accel_from_angles(o1.theta_ref, o1.phi_ref, 0, o1.u[2], &ux1, &uy1);
        CHECK_NEAR(ux1 - ux0, tau * 0.4, 1e-13);
        CHECK_NEAR(uy1 - uy0, 0.0, 1e-13);
    }
}

/* A loop delay: the pose is DP samples old when it arrives and the output reaches the
 * plant DI samples after it leaves. With pose_latency_s = DP Ts and input_latency_s =
 * DI Ts the estimate the laws use is the plant's state when the output lands, t + DI Ts
 * (exact for the sampled design on this exactly sampled plant once the observer error
 * has decayed), and the loop settles on the reference; without, the estimate lags. */
#define DP 4
#define DI 3
#define NSTEP 1400
static void test_loop_delay(void)
{
    static const int methods[2] = { QA_DISC_SAMPLED, QA_DISC_RK4 };
    int form, comp, mi;
    for (mi = 0; mi < 2; mi++)
    for (form = 0; form < 2; form++)
        for (comp = 0; comp < 2; comp++) {
            static double past[NSTEP + 1][3], hat[NSTEP + 1][3];
            qa_outer_params p = params(methods[mi], form);
            qa_outer c;
            qa_outer_output o;
            qa_real pose[6], cmd[DI + 1][3], pos0[3] = { 0, 0, 1 };
            qa_ref_sample r = hold(0.5, -0.3, 1.2, 0.0);
            point_mass m;
            double worst = 0;
            int k, i, j;
            memset(&m, 0, sizeof m);
            m.pos[2] = 1.0; m.xi[0] = 0.3; m.xi[1] = -0.2; m.xi[2] = -(double)QA_G;
            if (comp) { p.pose_latency_s = (qa_real)(DP * TS); p.input_latency_s = (qa_real)(DI * TS); }
            CHECK(qa_outer_init(&c, &p, pos0, 0) == QA_OK);
            CHECK(c.delay == (comp ? DP + DI : 0));
            for (j = 0; j <= DI; j++) { cmd[j][0] = 0; cmd[j][1] = 0; cmd[j][2] = QA_G; }
            for (k = 0; k <= NSTEP; k++) {
                for (i = 0; i < 3; i++) past[k][i] = m.pos[i];
                pm_pose(&m, pose);
                for (i = 0; i < 3; i++) pose[i] = (qa_real)past[k >= DP ? k - DP : 0][i];
                qa_outer_step(&c, pose, 1, &r, &o);
                for (i = 0; i < 3; i++) hat[k][i] = o.pos_hat[i];
                for (j = 0; j < DI; j++) for (i = 0; i < 3; i++) cmd[j][i] = cmd[j + 1][i];
                /* what the drone is told: (13) at the angle references, F/m (level) */
                cmd[DI][2] = o.thrust_n / (qa_real)MASS;
                qa_xy_accel_from_angles(o.theta_ref, o.phi_ref, 0, cmd[DI][2], &cmd[DI][0], &cmd[DI][1]);
                pm_step(&m, cmd[0]);       /* the output of DI samples ago lands now */
            }
            /* from 2 s (observer error < 1e-6 of its start) to the end: estimate vs the
             * state DI samples later, over the settling transient */
            for (k = 400; k + DI <= NSTEP; k++)
                for (i = 0; i < 3; i++) {
                    double e = fabs(hat[k][i] - past[k + DI][i]);
                    if (e > worst) worst = e;
                }
            printf("loop delay %d + %d samples, %s, form %d, compensated %d: max |q̂ − q(t + %d Ts)| = %.3g m, "
                   "final error %.3g m\n", DP, DI, mi ? "rk4" : "sampled", form, comp, DI, worst,
                   fabs(m.pos[0] - 0.5));
            if (comp) {
                /* RK4: the prediction is the plant's (qa_gpio_predict), not the observer's own
                 * map ad + ld C (its velocity-to-position term is 0.45 Ts: the loop diverged);
                 * what is left is the observer's hold bias while it moves */
                CHECK(worst < (QA_TEST_SINGLE ? 1e-3 : (mi ? 5e-4 : 1e-7)));
                CHECK(fabs(m.pos[0] - 0.5) < 1e-3 && fabs(m.pos[1] + 0.3) < 1e-3 && fabs(m.pos[2] - 1.2) < 1e-3);
            } else {
                CHECK(worst > 1e-3);        /* the lag the compensation removes */
            }
        }
    {   /* the latency changed in flight: refused values leave the loop as it was */
        qa_outer_params p = params(QA_DISC_SAMPLED, 1);
        qa_outer c;
        qa_real pos0[3] = { 0, 0, 1 };
        CHECK(qa_outer_init(&c, &p, pos0, 0) == QA_OK && c.delay == 0);
        CHECK(qa_outer_set_latency(&c, (qa_real)(DP * TS), (qa_real)(DI * TS)) == QA_OK && c.delay == DP + DI);
        CHECK(qa_outer_set_latency(&c, (qa_real)1.0, 0) == QA_ERR_CAPACITY && c.delay == DP + DI);
        CHECK(qa_outer_set_latency(&c, (qa_real)-1e-3, 0) == QA_ERR_PARAM && c.delay == DP + DI);
        CHECK(qa_outer_set_latency(&c, (qa_real)NAN, 0) == QA_ERR_NONFINITE && c.delay == DP + DI);
        CHECK(qa_outer_set_latency(&c, 0, 0) == QA_OK && c.delay == 0);
    }
    {   /* qa_wrap_pi in O(1) for any angle (a loop of 2π steps never ended beyond 1e16) */
        qa_real big[4] = { (qa_real)1e7, (qa_real)1e20, (qa_real)-3e30, (qa_real)(7.0 * QA_PI) };
        int n;
        for (n = 0; n < 4; n++) {
            qa_real w = qa_wrap_pi(big[n]);
            CHECK(w > -QA_PI && w <= QA_PI);
        }
        CHECK_NEAR(qa_wrap_pi((qa_real)(3.0 * QA_PI + 0.25)), -QA_PI + 0.25, 1e-12);
        CHECK_NEAR(qa_wrap_pi((qa_real)(-2.0 * QA_PI - 0.5)), -0.5, 1e-12);
        CHECK(qa_wrap_pi(-QA_PI) == QA_PI && qa_wrap_pi(QA_R(0.3)) == QA_R(0.3));
    }
    {   /* bounds: a delay beyond the history is refused */
        qa_outer_params p = params(QA_DISC_SAMPLED, 1);
        p.pose_latency_s = (qa_real)((QA_OUTER_MAX_DELAY + 1) * TS);
        CHECK(qa_outer_check(&p) == QA_ERR_CAPACITY);
        p.pose_latency_s = (qa_real)-0.01;
        CHECK(qa_outer_check(&p) == QA_ERR_PARAM);
        p.pose_latency_s = (qa_real)NAN;
        CHECK(qa_outer_check(&p) == QA_ERR_NONFINITE);
    }
}

int main(void)
{
    test_check_and_init();
    test_observer_poles();
    test_constant_disturbance();
    test_hover_thrust();
    test_reference_step();
    test_heading_loop();
    test_missing_sample();
    test_attitude_input();
    test_inner_lag_model();
    test_loop_delay();
    TEST_MAIN_END();
}
