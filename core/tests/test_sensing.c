/* sensing: RNG determinism and moments, motion-capture latency (exact sample count),
 * drop rate and noise std, link latency/jitter/loss statistics, FIFO order, holding. */
#include "quadadrc/sensing.h"
#include "qa_test.h"

static void test_rng(void)
{
    qa_rng a, b;
    double s = 0, s2 = 0, u = 0;
    int i, n = 200000, same = 1;
    qa_rng_seed(&a, 42); qa_rng_seed(&b, 42);
    for (i = 0; i < 100; i++) same &= qa_rng_next(&a) == qa_rng_next(&b);
    CHECK(same);
    qa_rng_seed(&a, 7);
    for (i = 0; i < n; i++) { double g = qa_rng_gauss(&a); s += g; s2 += g * g; u += qa_rng_uniform(&a); }
    printf("rng: gauss mean %.4f var %.4f, uniform mean %.4f (n %d)\n", s / n, s2 / n, u / n, n);
    CHECK(fabs(s / n) < 4.0 / sqrt(n));                 /* 4 sigma */
    CHECK(fabs(s2 / n - 1) < 4.0 * sqrt(2.0 / n));
    CHECK(fabs(u / n - 0.5) < 4.0 * sqrt(1.0 / 12 / n));
}

static void test_mocap_latency(void)
{
    /* Given 200 Hz, 15 ms latency, no noise or drops, when the pose is a ramp x = capture
     * number, then the frame read at capture k is capture k - 3 exactly, fresh each time. */
    qa_mocap_params p;
    qa_mocap m;
    qa_mocap_frame f;
    qa_real eta[3] = { 0, 0, 0 };
    int k, ok = 1, fresh_ok = 1;
    qa_mocap_params_default(&p);
    p.latency_s = 0.015; p.pos_noise_m = 0; p.ang_noise_rad = 0; p.drop_prob = 0;
    CHECK(qa_mocap_init(&m, &p) == QA_OK);
    for (k = 0; k < 1000; k++) {
        /* the caller's clock runs at 4 kHz: 20 steps per capture */
        int j;
        for (j = 0; j < 20; j++) {
            qa_real t = (qa_real)(k * 20 + j) / 4000, pos[3];
            int fr;
            pos[0] = (qa_real)(k * 20 + j) / 20; pos[1] = 0; pos[2] = 0;
            qa_mocap_capture(&m, t, pos, eta);
            fr = qa_mocap_read(&m, t, &f);
            if (j == 0 && k >= 3) { ok &= (f.index == k - 3) && (f.pos_m[0] == (qa_real)(k - 3)); fresh_ok &= fr; }
            if (j != 0) fresh_ok &= !fr;
            if (k < 3) ok &= (f.index == -1);
        }
    }
    CHECK(ok);
    CHECK(fresh_ok);
    CHECK(m.captured == 1000 && m.dropped == 0);
    CHECK(qa_mocap_init(&m, &p) == QA_OK);
    p.latency_s = 1.0; /* 200 frames in flight > ring */
    CHECK(qa_mocap_init(&m, &p) == QA_ERR_CAPACITY);
}

static void test_mocap_jitter(void)
{
    /* Given 200 Hz, 25 ms latency + U[0, 10 ms) jitter, no noise or drops, a reader at
     * 4 kHz: every frame is read 25–35 ms (+ one reader step) after its capture, in capture
     * order, none lost; the age's median is about 30 ms (order kept: a frame waits for the
     * one before it when that one drew 5 ms more, probability 1/8: both are then read at
     * once, the older one never seen). */
    qa_mocap_params p;
    qa_mocap m;
    qa_mocap_frame f;
    qa_real eta[3] = { 0, 0, 0 };
    int k, n = 0, last = -1, order_ok = 1, below = 0;
    double lo = 1, hi = 0;
    qa_mocap_params_default(&p);
    p.latency_s = QA_R(0.025); p.jitter_s = QA_R(0.010); p.pos_noise_m = 0; p.ang_noise_rad = 0; p.drop_prob = 0;
    CHECK(qa_mocap_init(&m, &p) == QA_OK);
    for (k = 0; k < 4000 * 20; k++) {
        qa_real t = (qa_real)k / 4000, pos[3] = { 0, 0, 0 };
        qa_mocap_capture(&m, t, pos, eta);
        if (qa_mocap_read(&m, t, &f)) {
            double a = (double)t - (double)f.t_capture_s;
            order_ok &= f.index > last;
            last = f.index;
            lo = a < lo ? a : lo;
            hi = a > hi ? a : hi;
            below += a < 0.030;
            n++;
        }
    }
    printf("mocap jitter: age %.4f … %.4f s, %d of %d read below 30 ms, %d captured, %d delivered\n",
           lo, hi, below, n, m.captured, m.delivered);
    CHECK(order_ok);
    CHECK(lo >= 0.025 - 1e-6 && hi <= 0.035 + 0.00025 + 1e-6);
    CHECK(m.delivered + m.count == m.captured && m.dropped == 0);
    /* read one by one but where a wait made two due at once (~1/8); about half below 30 ms */
    CHECK(n > 3300 && below > 0.45 * n && below < 0.65 * n);
    /* the capacity holds latency + jitter */
    p.latency_s = QA_R(0.25); p.jitter_s = QA_R(0.1);
    CHECK(qa_mocap_init(&m, &p) == QA_ERR_CAPACITY);
    p.jitter_s = QA_R(-0.001);
    CHECK(qa_mocap_check(&p) == QA_ERR_PARAM);
}

static void test_mocap_noise_drops(void)
{
    /* Given 1 % drops and 0.5 mm / 3.5 mrad noise, over 100 000 frames the drop rate is
     * within 4 sigma of 1 % and the noise std within 5 %; dropped frames are never fresh. */
    qa_mocap_params p;
    qa_mocap m;
    qa_mocap_frame f;
    qa_real pos[3] = { 1, 2, 3 }, eta[3] = { 3.1, 0.1, -0.2 };
    double sp = 0, sa = 0, rate, sd_p, sd_a;
    int k, n = 100000, fresh = 0, i, np = 0;
    qa_mocap_params_default(&p);
    p.latency_s = 0; p.drop_prob = 0.01; p.seed = 5;
    CHECK(qa_mocap_init(&m, &p) == QA_OK);
    for (k = 0; k < n; k++) {
        qa_real t = (qa_real)k / 200;
        qa_mocap_capture(&m, t, pos, eta);
        if (qa_mocap_read(&m, t, &f)) {
            fresh++;
            for (i = 0; i < 3; i++) {
                double dp = f.pos_m[i] - pos[i];
                double da = qa_wrap_pi(f.eta_rad[i] - eta[i]);
                sp += dp * dp; sa += da * da; np++;
            }
        }
    }
    rate = (double)m.dropped / n;
    sd_p = sqrt(sp / np); sd_a = sqrt(sa / np);
    printf("mocap: drop rate %.5f (1 %%), fresh %d = captured - dropped %d, noise std %.6f m (0.0005), "
           "%.6f rad (0.0035)\n", rate, fresh, m.captured - m.dropped, sd_p, sd_a);
    CHECK(fabs(rate - 0.01) < 4 * sqrt(0.01 * 0.99 / n));
    CHECK(fresh == m.captured - m.dropped);
    CHECK(fabs(sd_p / 0.0005 - 1) < 0.05);
    CHECK(fabs(sd_a / 0.0035 - 1) < 0.05);
}

static void test_link_stats(void)
{
    /* Given 12 ms + U[0, 6) ms and 1.5 % loss, sending every 20 ms (no FIFO binding):
     * mean delay 15 ms, std 6/sqrt(12) ms within 5 %, min >= 12, max < 18 ms, loss within
     * 4 sigma. Polled at 4 kHz, the packet is held until the next arrives. */
    qa_link_params p;
    qa_link l;
    qa_link_packet pk;
    qa_real v[4] = { 0, 0, 0, 0 }, init[4] = { 1500, 1500, 1000, 1500 };
    double s = 0, s2 = 0, mn = 1, mx = 0, m, sd;
    int k, n = 100000, got = 0, order_ok = 1, last_seq = -1;
    /* time stamps up to n · 20 ms = 2000 s: sent time, delay, arrival, poll time and a
     * difference of two of them round 4 times, u · 2000 s each in float, and the link
     * delivers within its own slack of 8 ε (1 + t) = 16 u (1 + t) (sensing.c time_slack):
     * 20 roundings of 2000 s (1e-12 in double) */
    const double t_tol = qa_test_tol(1e-12, 20, n * 0.02);
    qa_link_params_default(&p);
    p.seed = 9;
    CHECK(qa_link_init(&l, &p, init) == QA_OK);
    qa_link_poll(&l, 0, &pk);
    CHECK(pk.v[2] == 1000 && pk.seq == -1);
    for (k = 0; k < n; k++) {
        qa_real t = (qa_real)k * 0.02;
        int j;
        v[0] = (qa_real)k;
        qa_link_send(&l, t, v);
        for (j = 0; j < 80; j++) {
            qa_real tp = t + (qa_real)j / 4000;
            if (qa_link_poll(&l, tp, &pk)) {
                double d = pk.t_arrive_s - pk.t_sent_s;
                got++;
                s += d; s2 += d * d;
                if (d < mn) mn = d;
                if (d > mx) mx = d;
                order_ok &= pk.seq > last_seq && pk.v[0] == (qa_real)pk.seq;
                /* delivered at the first poll at or after its arrival */
                order_ok &= tp >= pk.t_arrive_s - t_tol && tp - pk.t_arrive_s < 1.0 / 4000 + t_tol;
                last_seq = pk.seq;
            }
        }
    }
    m = s / got; sd = sqrt(s2 / got - m * m);
    printf("link: delay mean %.5f s (0.015), std %.5f s (%.5f), min %.5f max %.5f; loss %.5f (0.015)\n",
           m, sd, 0.006 / sqrt(12.0), mn, mx, (double)l.lost / n);
    CHECK(fabs(m - 0.015) < 0.01 * 0.015);
    CHECK(fabs(sd / (0.006 / sqrt(12.0)) - 1) < 0.05);
    CHECK(mn >= 0.012 - t_tol && mx < 0.018 + t_tol);
    CHECK(fabs((double)l.lost / n - 0.015) < 4 * sqrt(0.015 * 0.985 / n));
    CHECK(got == n - l.lost);
    CHECK(order_ok);
}

static void test_link_fifo(void)
{
    /* Given jitter larger than the send period (20 ms jitter, 5 ms sends), arrivals are
     * still in send order and never earlier than latency. */
    qa_link_params p;
    qa_link l;
    qa_link_packet pk;
    qa_real v[4] = { 0, 0, 0, 0 };
    double last_arr = -1;
    int k, ok = 1, last_seq = -1, got = 0;
    qa_link_params_default(&p);
    p.jitter_s = 0.02; p.loss_prob = 0;
    CHECK(qa_link_init(&l, &p, 0) == QA_OK);
    for (k = 0; k < 20000; k++) {
        qa_real t = (qa_real)k * 0.005;
        v[0] = (qa_real)k;
        CHECK(qa_link_send(&l, t, v) == 1);
        qa_link_poll(&l, t, &pk);
        if (pk.seq >= 0 && pk.seq != last_seq) {
            ok &= pk.seq > last_seq && pk.t_arrive_s >= last_arr && pk.t_arrive_s - pk.t_sent_s >= 0.012 - 1e-12;
            last_seq = pk.seq; last_arr = pk.t_arrive_s; got++;
        }
    }
    CHECK(ok);
    CHECK(got > 1000);
    CHECK(l.overflowed == 0);
}

int main(void)
{
    test_rng();
    test_mocap_latency();
    test_mocap_jitter();
    test_mocap_noise_drops();
    test_link_stats();
    test_link_fifo();
    TEST_MAIN_END();
}
