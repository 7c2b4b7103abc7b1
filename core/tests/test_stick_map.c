/* stick_map: Betaflight rate curves, angle/yaw/thrust <-> us round trips, saturation,
 * sign conventions and non-finite inputs. */
#include "quadadrc/stick_map.h"
#include "qa_test.h"

#define DEG (3.14159265358979323846 / 180.0)

static int is_integer_us(qa_real us)
{
    double d = (double)us;
    return d == (double)(long)d && d >= 1000.0 && d <= 2000.0;
}

static void test_defaults_linear(void)
{
    qa_stick_map m;
    unsigned f = 0;
    qa_stick_map_default(&m);
    CHECK(qa_stick_map_validate(&m) == QA_OK);
    /* Given linear ACTUAL 67/67 rates and angle_limit 60: angle = 60 * (us - 1500) / 500 */
    CHECK_NEAR(qa_stick_rate_dps(&m, QA_AXIS_ROLL, QA_R(1.0)), 670.0, 1e-4);
    CHECK_NEAR(qa_stick_rate_dps(&m, QA_AXIS_ROLL, QA_R(0.5)), 335.0, 1e-4);
    CHECK_NEAR(qa_stick_us_to_angle(&m, 0, QA_R(1500.0), &f), 0.0, 1e-12);
    CHECK_NEAR(qa_stick_us_to_angle(&m, 0, QA_R(2000.0), &f), 60.0 * DEG, 1e-5);
    CHECK_NEAR(qa_stick_us_to_angle(&m, 1, QA_R(1000.0), &f), -60.0 * DEG, 1e-5);
    CHECK_NEAR(qa_stick_us_to_angle(&m, 0, QA_R(1583.0), &f), 60.0 * 83.0 / 500.0 * DEG, 1e-6);
    CHECK(f == 0);
    /* 10 deg -> 83.33 us -> rounds to 1583 */
    CHECK_NEAR(qa_stick_angle_to_us(&m, 0, QA_R(10.0) * (qa_real)DEG, &f), 1583.0, 0.0);
    CHECK_NEAR(qa_stick_angle_to_us(&m, 1, QA_R(-10.0) * (qa_real)DEG, &f), 1417.0, 0.0);
    /* yaw: 670 deg/s at full stick, stick above mid is a negative r (nose right) */
    CHECK_NEAR(qa_stick_us_to_yaw_rate(&m, QA_R(2000.0), &f), -670.0 * DEG, 1e-4);
    CHECK_NEAR(qa_stick_us_to_yaw_rate(&m, QA_R(1250.0), &f), 335.0 * DEG, 1e-4);
    CHECK(f == 0);
}

static void test_sign_conventions(void)
{
    qa_stick_map m;
    qa_real phi, theta, r;
    qa_stick_map_default(&m);
    /* roll stick right (above mid) -> roll right -> phi > 0 in FLU; phi > 0 gives
     * y'' = -(F/m) sin(phi) < 0 (toward the right, -y) at psi = theta = 0, eq. (2) */
    phi = qa_stick_us_to_angle(&m, QA_AXIS_ROLL, QA_R(1600.0), 0);
    CHECK(phi > 0);
    CHECK(-(double)QA_SIN(phi) < 0);
    /* pitch stick forward (above mid) -> nose down -> theta > 0 -> x'' = (F/m) sin(theta)
     * > 0, eq. (1): forward flight toward +x */
    theta = qa_stick_us_to_angle(&m, QA_AXIS_PITCH, QA_R(1600.0), 0);
    CHECK(theta > 0);
    CHECK((double)QA_SIN(theta) > 0);
    /* yaw stick right -> nose right (clockwise from above) -> r < 0 with z up */
    r = qa_stick_us_to_yaw_rate(&m, QA_R(1600.0), 0);
    CHECK(r < 0);
    /* and the inverse maps keep the sides */
    CHECK(qa_stick_angle_to_us(&m, QA_AXIS_ROLL, QA_R(0.1), 0) > 1500);
    CHECK(qa_stick_angle_to_us(&m, QA_AXIS_PITCH, QA_R(0.1), 0) > 1500);
    CHECK(qa_stick_yaw_rate_to_us(&m, QA_R(-1.0), 0) > 1500);
}

static void test_rate_curves(void)
{
    qa_stick_map m;
    qa_stick_map_default(&m);
    /* BETAFLIGHT rates: rc_rate 100, srate 70, expo 20 */
    m.rates_type = QA_RATES_BETAFLIGHT;
    m.rates[0].rc_rate = QA_R(100.0);
    m.rates[0].super_rate = QA_R(70.0);
    m.rates[0].expo = QA_R(20.0);
    CHECK(qa_stick_map_validate(&m) == QA_OK);
    /* x = 1: 200 * 1 * 1 / (1 - 0.7) = 666.67 */
    CHECK_NEAR(qa_stick_rate_dps(&m, 0, QA_R(1.0)), 200.0 / 0.3, 1e-3);
    /* x = 0.5: expo 0.5*0.125*0.2 + 0.5*0.8 = 0.4125; 200*0.4125/(1-0.35) */
    CHECK_NEAR(qa_stick_rate_dps(&m, 0, QA_R(0.5)), 200.0 * 0.4125 / 0.65, 1e-3);
    CHECK_NEAR(qa_stick_rate_dps(&m, 0, QA_R(-0.5)), -200.0 * 0.4125 / 0.65, 1e-3);
    /* rc_rate above 2.0 grows by 14.54 per unit: rc 250 -> 2.5 + 14.54*0.5 = 9.77 */
    m.rates[0].rc_rate = QA_R(250.0);
    m.rates[0].super_rate = QA_R(0.0);
    m.rates[0].expo = QA_R(0.0);
    CHECK_NEAR(qa_stick_rate_dps(&m, 0, QA_R(1.0)), 200.0 * 9.77, 1e-2);
    /* rate_limit clamps: srate 70 on top -> 1954/0.3 > 1998 */
    m.rates[0].super_rate = QA_R(70.0);
    CHECK_NEAR(qa_stick_rate_dps(&m, 0, QA_R(1.0)), 1998.0, 1e-3);
    /* ACTUAL rates: Betaflight 4.3+ defaults centre 7 (70 deg/s), max 67 (670), expo 54 */
    m.rates_type = QA_RATES_ACTUAL;
    m.rates[1].rc_rate = QA_R(7.0);
    m.rates[1].super_rate = QA_R(67.0);
    m.rates[1].expo = QA_R(0.0);
    CHECK_NEAR(qa_stick_rate_dps(&m, 1, QA_R(0.5)), 70.0 * 0.5 + 600.0 * 0.25, 1e-3);
    CHECK_NEAR(qa_stick_rate_dps(&m, 1, QA_R(1.0)), 670.0, 1e-3);
    m.rates[1].expo = QA_R(54.0);
    CHECK_NEAR(qa_stick_rate_dps(&m, 1, QA_R(0.5)),
               35.0 + 600.0 * 0.5 * (0.03125 * 0.54 + 0.5 * 0.46), 1e-3);
    CHECK_NEAR(qa_stick_rate_dps(&m, 1, QA_R(1.0)), 670.0, 1e-3);
}

static void test_angle_round_trips(void)
{
    qa_stick_map m;
    int i, ok_int = 1, ok_rt = 1, ok_back = 1, cfg;
    double worst = 0.0, q;
    for (cfg = 0; cfg < 4; cfg++) {
        qa_stick_map_default(&m);
        if (cfg == 1) m.deadband_us = QA_R(10.0);
        if (cfg == 2) { /* non-linear BETAFLIGHT rates, 4.5 angle-from-rates */
            m.rates_type = QA_RATES_BETAFLIGHT;
            m.rates[0].rc_rate = m.rates[1].rc_rate = QA_R(100.0);
            m.rates[0].super_rate = m.rates[1].super_rate = QA_R(70.0);
            m.rates[0].expo = m.rates[1].expo = QA_R(20.0);
        }
        if (cfg == 3) { m.angle_limit_deg = QA_R(55.0); m.angle_from_rates = 0; }
        CHECK(qa_stick_map_validate(&m) == QA_OK);
        /* us -> angle -> us is exact for every integer us */
        for (i = 1000; i <= 2000; i++) {
            unsigned f = 0;
            qa_real a = qa_stick_us_to_angle(&m, i & 1, (qa_real)i, &f);
            qa_real back = qa_stick_angle_to_us(&m, i & 1, a, &f);
            qa_real expect = (qa_real)i;
            if (cfg == 1 && i >= 1490 && i <= 1510) expect = QA_R(1500.0); /* deadband */
            if (back != expect || f != 0) ok_back = 0;
        }
        /* angle -> us -> angle within half a us of the local slope */
        for (i = -600; i <= 600; i++) {
            unsigned f = 0;
            double ang = (double)i * 0.0999 * DEG;  /* -59.94..59.94 deg */
            qa_real us = qa_stick_angle_to_us(&m, QA_AXIS_ROLL, (qa_real)ang, &f);
            qa_real a2 = qa_stick_us_to_angle(&m, QA_AXIS_ROLL, us, &f);
            qa_real up = qa_stick_us_to_angle(&m, QA_AXIS_ROLL, us + QA_R(1.0), 0);
            qa_real dn = qa_stick_us_to_angle(&m, QA_AXIS_ROLL, us - QA_R(1.0), 0);
            /* local slope per us: the larger one-sided difference (the ends clamp) */
            double s_up = fabs((double)(up - a2)), s_dn = fabs((double)(a2 - dn));
            double slope = s_up > s_dn ? s_up : s_dn;
            double e = fabs((double)a2 - ang);
            double tol = 0.5 * slope * 1.02 + 1e-6;
            if (cfg == 3 && fabs(ang) > 55.0 * DEG) continue;
            if (cfg == 1 && fabs((double)us - 1500.0) < 0.5) {
                tol = (10.0 + 0.5) * 60.0 / 490.0 * DEG; /* inside the deadband */
            }
            if (!is_integer_us(us)) ok_int = 0;
            if (e > tol) ok_rt = 0;
            if (cfg == 0 && e > worst) worst = e;
        }
    }
    CHECK(ok_back);
    CHECK(ok_int);
    CHECK(ok_rt);
    /* linear case: the quantum is 60/500 deg = 0.12 deg, so the error is <= 0.06 deg */
    q = 0.06 * DEG;
    CHECK(worst <= q + 1e-6);
    CHECK(worst > 0.5 * q); /* and the bound is tight (the rounding really happens) */
}

static void test_angle_from_rates_nonlinear(void)
{
    qa_stick_map m;
    qa_stick_map_default(&m);
    m.rates_type = QA_RATES_BETAFLIGHT;
    m.rates[0].rc_rate = QA_R(100.0);
    m.rates[0].super_rate = QA_R(70.0);
    m.rates[0].expo = QA_R(20.0);
    /* 4.5+: target = 60 * rate(0.5) / rate(1) = 60 * 126.92 / 666.67 = 11.42 deg */
    CHECK_NEAR(qa_stick_angle_target_deg(&m, 0, QA_R(0.5)),
               60.0 * (200.0 * 0.4125 / 0.65) / (200.0 / 0.3), 1e-3);
    /* 4.3/4.4: target = 55 * deflection, independent of the rates */
    m.angle_from_rates = 0;
    m.angle_limit_deg = QA_R(55.0);
    CHECK_NEAR(qa_stick_angle_target_deg(&m, 0, QA_R(0.5)), 27.5, 1e-5);
}

static void test_yaw_round_trip(void)
{
    qa_stick_map m;
    int i, ok = 1, cfg;
    for (cfg = 0; cfg < 2; cfg++) {
        qa_stick_map_default(&m);
        if (cfg == 1) {
            m.rates[2].rc_rate = QA_R(7.0);
            m.rates[2].expo = QA_R(30.0);
        }
        for (i = 1000; i <= 2000; i++) {
            unsigned f = 0;
            qa_real r = qa_stick_us_to_yaw_rate(&m, (qa_real)i, &f);
            if (qa_stick_yaw_rate_to_us(&m, r, &f) != (qa_real)i || f != 0) ok = 0;
        }
    }
    CHECK(ok);
    /* linear: 1.34 deg/s per us; 90 deg/s -> 67.16 us -> rounds to 67 */
    qa_stick_map_default(&m);
    CHECK_NEAR(qa_stick_yaw_rate_to_us(&m, QA_R(-90.0) * (qa_real)DEG, 0), 1567.0, 0.0);
}

static void test_saturation_and_nonfinite(void)
{
    qa_stick_map m;
    unsigned f;
    qa_real v;
    qa_stick_map_default(&m);
    f = 0;
    CHECK(qa_stick_angle_to_us(&m, 0, QA_R(80.0) * (qa_real)DEG, &f) == QA_R(2000.0));
    CHECK(f == QA_STICK_SAT_ROLL);
    f = 0;
    CHECK(qa_stick_angle_to_us(&m, 1, QA_R(-80.0) * (qa_real)DEG, &f) == QA_R(1000.0));
    CHECK(f == QA_STICK_SAT_PITCH);
    f = 0;
    v = qa_stick_us_to_angle(&m, 0, QA_R(2100.0), &f);
    CHECK_NEAR(v, 60.0 * DEG, 1e-5);
    CHECK(f == QA_STICK_SAT_ROLL);
    f = 0;
    CHECK(qa_stick_yaw_rate_to_us(&m, QA_R(20.0), &f) == QA_R(1000.0)); /* > 670 deg/s */
    CHECK(f == QA_STICK_SAT_YAW);
    f = 0;
    CHECK(qa_stick_thrust_to_us(&m, QA_R(40.0), &f) == QA_R(2000.0));
    CHECK(f == QA_STICK_SAT_THROTTLE);
    f = 0;
    CHECK(qa_stick_thrust_to_us(&m, QA_R(-1.0), &f) == QA_R(1000.0));
    CHECK(f == QA_STICK_SAT_THROTTLE);
    /* non-finite -> centre sticks, minimum throttle, flags, never NaN */
    {
        qa_real bad[3];
        int k;
        bad[0] = (qa_real)NAN; bad[1] = (qa_real)INFINITY; bad[2] = -(qa_real)INFINITY;
        for (k = 0; k < 3; k++) {
            f = 0;
            CHECK(qa_stick_angle_to_us(&m, 0, bad[k], &f) == QA_R(1500.0));
            CHECK(qa_stick_angle_to_us(&m, 1, bad[k], &f) == QA_R(1500.0));
            CHECK(qa_stick_yaw_rate_to_us(&m, bad[k], &f) == QA_R(1500.0));
            CHECK(qa_stick_thrust_to_us(&m, bad[k], &f) == QA_R(1000.0));
            CHECK(f == (QA_STICK_NAN_ROLL | QA_STICK_NAN_PITCH | QA_STICK_NAN_YAW |
                        QA_STICK_NAN_THROTTLE));
            f = 0;
            CHECK(qa_stick_us_to_angle(&m, 0, bad[k], &f) == 0);
            CHECK(qa_stick_us_to_yaw_rate(&m, bad[k], &f) == 0);
            v = qa_stick_us_to_thrust(&m, bad[k], &f);
            CHECK(qa_isfinite(v) && v == qa_stick_us_to_thrust(&m, QA_R(1000.0), 0));
            CHECK(f == (QA_STICK_NAN_ROLL | QA_STICK_NAN_YAW | QA_STICK_NAN_THROTTLE));
        }
    }
    /* whole-frame helpers */
    {
        qa_stick_setpoint sp, back;
        qa_rc_channels rc;
        sp.roll_rad = (qa_real)NAN;
        sp.pitch_rad = QA_R(5.0) * (qa_real)DEG;
        sp.yaw_rate_rad_s = QA_R(0.0);
        sp.thrust_n = QA_R(4.4145);
        f = qa_stick_map_to_rc(&m, &sp, &rc);
        CHECK(f == QA_STICK_NAN_ROLL);
        CHECK(rc.roll_us == QA_R(1500.0) && rc.yaw_us == QA_R(1500.0));
        CHECK(is_integer_us(rc.pitch_us) && is_integer_us(rc.throttle_us));
        f = qa_stick_map_from_rc(&m, &rc, &back);
        CHECK(f == 0);
        CHECK_NEAR(back.pitch_rad, 5.0 * DEG, 0.06 * DEG + 1e-9);
        CHECK_NEAR(back.thrust_n, 4.4145, 0.03);
    }
}

static void test_thrust_parametric(void)
{
    qa_stick_map m;
    int i, ok = 1;
    qa_stick_map_default(&m);
    /* F = 25 t^2, t = (us - 1050) / 950 */
    CHECK_NEAR(qa_stick_us_to_thrust(&m, QA_R(2000.0), 0), 25.0, 1e-4);
    CHECK_NEAR(qa_stick_us_to_thrust(&m, QA_R(1000.0), 0), 0.0, 1e-12);
    CHECK_NEAR(qa_stick_us_to_thrust(&m, QA_R(1050.0), 0), 0.0, 1e-12);
    CHECK_NEAR(qa_stick_us_to_thrust(&m, QA_R(1525.0), 0), 6.25, 1e-4);
    CHECK_NEAR(qa_stick_throttle_fraction(&m, QA_R(1525.0), 0), 0.5, 1e-6);
    /* thrust -> us -> thrust within half a us of slope (max slope 2*25/950 N/us) */
    for (i = 1; i < 250; i++) {
        unsigned f = 0;
        double F = 0.1 * i;
        qa_real us = qa_stick_thrust_to_us(&m, (qa_real)F, &f);
        qa_real F2 = qa_stick_us_to_thrust(&m, us, &f);
        double slope = 2.0 * 25.0 / 950.0 * sqrt(F / 25.0); /* dF/dus at F */
        if (!is_integer_us(us) || f != 0) ok = 0;
        if (fabs((double)F2 - F) > 0.5 * slope * 1.05 + 1e-4) ok = 0;
    }
    CHECK(ok);
    /* hover point helper: 0.45 kg at 1400 us */
    CHECK(qa_stick_map_set_thrust_hover(&m, QA_R(1400.0), QA_R(0.45) * QA_G, QA_R(2.0),
                                        QA_R(0.1)) == QA_OK);
    CHECK_NEAR(qa_stick_us_to_thrust(&m, QA_R(1400.0), 0), 0.45 * 9.81, 1e-4);
    CHECK_NEAR(qa_stick_thrust_to_us(&m, QA_R(0.45) * QA_G, 0), 1400.0, 0.0);
    /* with the offset u0 = 0.1 the idle thrust is F_max * 0.01 */
    CHECK_NEAR(qa_stick_us_to_thrust(&m, QA_R(1000.0), 0), 0.01 * (double)m.thrust_max_n, 1e-5);
    CHECK(qa_stick_map_set_thrust_hover(&m, QA_R(1000.0), QA_R(4.0), QA_R(2.0), QA_R(0.0)) ==
          QA_ERR_PARAM);
    CHECK(qa_stick_map_set_thrust_hover(&m, QA_R(1400.0), (qa_real)NAN, QA_R(2.0), QA_R(0.0)) ==
          QA_ERR_NONFINITE);
}

static void test_thrust_table(void)
{
    qa_stick_map m;
    qa_real us[6], fn[6];
    int i, ok = 1;
    qa_stick_map_default(&m);
    us[0] = QA_R(1000.0); fn[0] = QA_R(0.2);
    us[1] = QA_R(1100.0); fn[1] = QA_R(0.5);
    us[2] = QA_R(1300.0); fn[2] = QA_R(2.0);
    us[3] = QA_R(1500.0); fn[3] = QA_R(5.0);
    us[4] = QA_R(1800.0); fn[4] = QA_R(11.0);
    us[5] = QA_R(2000.0); fn[5] = QA_R(15.0);
    CHECK(qa_stick_map_set_thrust_table(&m, us, fn, 1) == QA_ERR_CAPACITY);
    CHECK(qa_stick_map_set_thrust_table(&m, us, fn, 6) == QA_OK);
    CHECK_NEAR(qa_stick_us_to_thrust(&m, QA_R(1400.0), 0), 3.5, 1e-5);
    CHECK_NEAR(qa_stick_us_to_thrust(&m, QA_R(1800.0), 0), 11.0, 1e-5);
    CHECK_NEAR(qa_stick_thrust_to_us(&m, QA_R(3.5), 0), 1400.0, 0.0);
    CHECK_NEAR(qa_stick_thrust_to_us(&m, QA_R(8.0), 0), 1650.0, 0.0);
    /* every integer us maps back to itself (steepest segment 0.02 N/us > 0) */
    for (i = 1000; i <= 2000; i++) {
        unsigned f = 0;
        qa_real F = qa_stick_us_to_thrust(&m, (qa_real)i, &f);
        if (qa_stick_thrust_to_us(&m, F, &f) != (qa_real)i || f != 0) ok = 0;
    }
    CHECK(ok);
    {
        unsigned f = 0;
        CHECK(qa_stick_thrust_to_us(&m, QA_R(16.0), &f) == QA_R(2000.0));
        CHECK(f == QA_STICK_SAT_THROTTLE);
        f = 0;
        CHECK(qa_stick_thrust_to_us(&m, QA_R(0.1), &f) == QA_R(1000.0));
        CHECK(f == QA_STICK_SAT_THROTTLE);
    }
    /* non-monotone tables are refused and leave the map unchanged */
    fn[3] = QA_R(1.5);
    CHECK(qa_stick_map_set_thrust_table(&m, us, fn, 6) == QA_ERR_PARAM);
    CHECK_NEAR(qa_stick_us_to_thrust(&m, QA_R(1400.0), 0), 3.5, 1e-5);
    fn[3] = (qa_real)NAN;
    CHECK(qa_stick_map_set_thrust_table(&m, us, fn, 6) == QA_ERR_NONFINITE);
}

static void test_validate(void)
{
    qa_stick_map m;
    CHECK(qa_stick_map_validate(0) == QA_ERR_NULL);
    qa_stick_map_default(&m); m.angle_limit_deg = (qa_real)NAN;
    CHECK(qa_stick_map_validate(&m) == QA_ERR_NONFINITE);
    qa_stick_map_default(&m); m.angle_limit_deg = QA_R(0.0);
    CHECK(qa_stick_map_validate(&m) == QA_ERR_PARAM);
    qa_stick_map_default(&m); m.sign[1] = 0;
    CHECK(qa_stick_map_validate(&m) == QA_ERR_PARAM);
    qa_stick_map_default(&m); m.rates_type = 7;
    CHECK(qa_stick_map_validate(&m) == QA_ERR_METHOD);
    qa_stick_map_default(&m); m.rates[2].rc_rate = QA_R(0.0); m.rates[2].super_rate = QA_R(0.0);
    CHECK(qa_stick_map_validate(&m) == QA_ERR_PARAM); /* zero max rate */
    qa_stick_map_default(&m); m.us_mid = QA_R(2500.0);
    CHECK(qa_stick_map_validate(&m) == QA_ERR_PARAM);
    qa_stick_map_default(&m); m.thrust_gamma = QA_R(0.0);
    CHECK(qa_stick_map_validate(&m) == QA_ERR_PARAM);
    qa_stick_map_default(&m); m.deadband_us = QA_R(600.0);
    CHECK(qa_stick_map_validate(&m) == QA_ERR_PARAM);
}

int main(void)
{
    test_defaults_linear();
    test_sign_conventions();
    test_rate_curves();
    test_angle_round_trips();
    test_angle_from_rates_nonlinear();
    test_yaw_round_trip();
    test_saturation_and_nonfinite();
    test_thrust_parametric();
    test_thrust_table();
    test_validate();
    TEST_MAIN_END();
}
