/* wind: the §8 table on the fan axis, interpolation, cone and its smooth edge, taper,
 * the fan's force from the rigid body's drag = ½ρC_dA v², uniform wind, turbulence std
 * and correlation. */
#include "quadadrc/wind.h"
#include "qa_test.h"

static void test_table_and_force(void)
{
    /* Given the §8 fan at x = -3 m and a drone at rest on the axis (level, yaw 0) with
     * only quadratic drag ½ρC_dA = ½ · 1.2 · 0.01 = 0.006, then at each table distance
     * the air speed is the table's and the force is ½ρC_dA v² along +x. */
    qa_wind_params p;
    qa_wind w;
    qa_rigid_params b;
    qa_rigid_state s;
    static const double d[5] = { 1, 2, 3, 4, 5 }, v[5] = { 4.5, 3.4, 2.5, 1.7, 1.0 };
    double rho = 1.2, cda = 0.01;
    int i;
    qa_wind_params_default(&p);
    CHECK(qa_wind_init(&w, &p) == QA_OK);
    CHECK(qa_rigid_params_default(&b) == QA_OK);
    for (i = 0; i < 3; i++) b.drag_lin[i] = 0;
    b.drag_quad[0] = b.drag_quad[1] = 0.5 * rho * cda;
    CHECK(qa_rigid_params_init(&b) == QA_OK);
    for (i = 0; i < 5; i++) {
        qa_real pos[3] = { 0, 0, 1 }, air[3], f[3];
        pos[0] = -3 + d[i];
        CHECK(qa_rigid_state_init(&b, &s, pos, 0) == QA_OK);
        qa_wind_eval(&w, pos, air);
        CHECK_NEAR(air[0], v[i], 1e-12);
        CHECK_NEAR(air[1], 0, 1e-15);
        CHECK(qa_wind_force_on_body(&b, &s, air, f) == QA_OK);
        printf("fan: d %.0f m, air %.2f m/s, force %.5f N, 0.5 rho CdA v^2 %.5f N\n", d[i], (double)air[0],
               (double)f[0], 0.5 * rho * cda * v[i] * v[i]);
        CHECK_NEAR(f[0], 0.5 * rho * cda * v[i] * v[i], 1e-12);
        CHECK_NEAR(f[1], 0, 1e-12);
        CHECK_NEAR(f[2], 0, 1e-12);
    }
    /* midpoints interpolate linearly; before the first point the first speed holds */
    {
        qa_real pos[3] = { -3 + 2.5, 0, 1 };
        CHECK_NEAR(qa_wind_fan_speed(&w, pos), 0.5 * (3.4 + 2.5), 1e-12);
        pos[0] = -3 + 0.3;
        CHECK_NEAR(qa_wind_fan_speed(&w, pos), 4.5, 1e-12);
        pos[0] = -3 - 0.1; /* behind the fan */
        CHECK_NEAR(qa_wind_fan_speed(&w, pos), 0, 0);
        pos[0] = -3 + 5.5; /* taper: half way over 1 m */
        CHECK_NEAR(qa_wind_fan_speed(&w, pos), 0.5, 1e-12);
        pos[0] = -3 + 6.5;
        CHECK_NEAR(qa_wind_fan_speed(&w, pos), 0, 0);
    }
    /* with the default body (linear drag too) the force is lin v + quad v² */
    {
        qa_rigid_params bd;
        qa_real pos[3] = { -1, 0, 1 }, air[3], f[3];
        CHECK(qa_rigid_params_default(&bd) == QA_OK);
        CHECK(qa_rigid_state_init(&bd, &s, pos, 0) == QA_OK);
        qa_wind_eval(&w, pos, air);
        CHECK(qa_wind_force_on_body(&bd, &s, air, f) == QA_OK);
        CHECK_NEAR(f[0], bd.drag_lin[0] * 3.4 + bd.drag_quad[0] * 3.4 * 3.4, 1e-12);
    }
    p.beyond = QA_WIND_BEYOND_ZERO;
    CHECK(qa_wind_init(&w, &p) == QA_OK);
    {
        qa_real pos[3] = { -3 + 5.0, 0, 1 };
        CHECK_NEAR(qa_wind_fan_speed(&w, pos), 1.0, 1e-12);
        pos[0] = -3 + 5.001;
        CHECK_NEAR(qa_wind_fan_speed(&w, pos), 0, 0);
    }
}

static void test_cone(void)
{
    /* Given the cone r(d) = 0.5 + 0.25 (d - 1), edge 40 % of r: full speed well inside,
     * zero well outside, continuous and monotone across the edge. */
    qa_wind_params p;
    qa_wind w;
    double d = 3, r = 0.5 + 0.25 * (d - 1), h = 0.4 * r, prev = 1e9, maxjump = 0;
    int k, mono = 1;
    qa_wind_params_default(&p);
    CHECK(qa_wind_init(&w, &p) == QA_OK);
    for (k = 0; k <= 2000; k++) {
        double rho = 2.0 * r * k / 2000;
        qa_real pos[3];
        double v;
        pos[0] = -3 + d; pos[1] = rho * 0.6; pos[2] = 1 + rho * 0.8;
        v = qa_wind_fan_speed(&w, pos);
        if (rho <= r - h / 2) CHECK_NEAR(v, 2.5, 1e-12);
        if (rho >= r + h / 2) CHECK_NEAR(v, 0, 0);
        if (prev < 1e9) { if (v > prev + 1e-12) mono = 0; if (fabs(v - prev) > maxjump) maxjump = fabs(v - prev); }
        prev = v;
    }
    printf("cone: r(3 m) %.3f m, largest step between samples 1.5 mm apart %.4f m/s\n", r, maxjump);
    CHECK(mono);
    /* smoothstep slope <= 1.5 / h; in float the positions (|pos| < 4 m) carry their
     * rounding into the radius, times the same slope */
    CHECK(maxjump < 2.5 * 1.5 * (2 * r / 2000) / h + qa_test_tol(1e-9, QA_TEST_OPS, 2.5 * 1.5 / h * 4.0));
}

static void test_uniform_and_turbulence(void)
{
    /* Given a uniform 1 m/s along y and 0.3 m/s turbulence (τ 0.5 s) with the fan off,
     * the mean is the uniform wind, the std 0.3 within 5 %, and the lag-τ autocorrelation
     * e^-1 within 0.05. */
    qa_wind_params p;
    qa_wind w;
    qa_real pos[3] = { 0, 0, 1 }, air[3];
    double s = 0, s2 = 0, c = 0, prevs[1000];
    int k, n = 2000000, lag = 500, m = 0;
    double dt = 0.001, x;
    qa_wind_params_default(&p);
    p.fan_enabled = 0;
    p.uniform_mps[1] = 1.0;
    p.turb_sigma_mps[0] = 0.3;
    p.turb_tau_s = 0.5;
    CHECK(qa_wind_init(&w, &p) == QA_OK);
    for (k = 0; k < n; k++) {
        qa_wind_eval(&w, pos, air);
        CHECK(air[1] == 1.0 && air[2] == 0);
        x = air[0];
        s += x; s2 += x * x;
        if (k >= lag) { c += x * prevs[k % lag]; m++; }
        prevs[k % lag] = x;
        qa_wind_advance(&w, dt);
    }
    {
        double mean = s / n, sd = sqrt(s2 / n - mean * mean), rho = (c / m - mean * mean) / (sd * sd);
        printf("turbulence: mean %.4f, std %.4f (0.3), autocorrelation at tau %.4f (%.4f)\n", mean, sd, rho, exp(-1.0));
        /* 2e6 samples but ~2000 correlation times: the mean's std is about 0.3 / sqrt(1000) */
        CHECK(fabs(mean) < 4 * 0.3 / sqrt(1000.0));
        CHECK(fabs(sd / 0.3 - 1) < 0.05);
        CHECK(fabs(rho - exp(-1.0)) < 0.05);
    }
    p.table_len = 0;
    p.fan_enabled = 1;
    CHECK(qa_wind_init(&w, &p) == QA_ERR_PARAM);
}

int main(void)
{
    test_table_and_force();
    test_cone();
    test_uniform_and_turbulence();
    TEST_MAIN_END();
}
