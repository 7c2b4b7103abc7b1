/* sim_batch: the polynomial sin, cos and atan of the data-parallel batch against libm, and
 * the batch's summaries against qa_sim_run's for a mixed batch (a partial block, a vehicle
 * of another law that goes through the scalar path, a full block whose lanes have their own
 * references (Lissajous, circle with a yaw sine, a take-off segment then a Lissajous), a
 * partial block, a diverging vehicle). */
#include <string.h>
#include "quadadrc/sim.h"
#include "qa_test.h"

#define NV (QA_SIM_BLOCK + 8) /* 0–4, [5] scalar, 6 … QA_SIM_BLOCK + 5 a full block, the rest */

static void base_config(qa_sim_config *c)
{
    int i;
    memset(c, 0, sizeof *c);
    c->plant.mass_kg = 1.0; c->plant.ixx = 0.0142; c->plant.iyy = 0.0142; c->plant.izz = 0.0071;
    c->plant.g = 9.81; c->plant.gyroscopic = 1;
    c->outer_loop.g = 9.81;
    for (i = 0; i < QA_CH_N; i++) { c->plant.dist[i].amp[0] = 0.1; c->plant.dist[i].freq[0] = 1.0; }
    c->plant.dist[0].drag = 0.1; c->plant.dist[0].freq[0] = 0.5; c->plant.dist[1].phase[0] = 1.5707963267948966;
    c->reference.count = 1;
    c->reference.seg[0].kind = QA_REF_LISSAJOUS;
    c->reference.seg[0].amp[0] = 1.0; c->reference.seg[0].amp[1] = 1.0; c->reference.seg[0].amp[2] = 0.5;
    c->reference.seg[0].freq[0] = 0.3; c->reference.seg[0].freq[1] = 0.6; c->reference.seg[0].freq[2] = 0.3;
    c->reference.seg[0].offset[2] = 1.0;
    c->x0[0] = 0.2; c->x0[1] = -0.2;
    c->dt_s = 0.001; c->outer_loop.period_s = 0.001; c->duration_s = 4.0; c->transient_s = 1.0; c->log_every = 1;
    c->integrator = QA_INT_EULER; c->outer = QA_OUTER_ADRC; c->attitude = QA_ATT_ADRC;
    c->outer_loop.z.mass_kg = 1.0; c->outer_loop.z.k0z = 9; c->outer_loop.z.k1z = 6; c->outer_loop.z.thrust_min_n = 0; c->outer_loop.z.thrust_max_n = 40;
    c->outer_loop.z.tilt_cos_min = 0.2;
    for (i = 0; i < 2; i++) { c->outer_loop.xy.k0[i] = 4; c->outer_loop.xy.k1[i] = 4; }
    c->outer_loop.xy.angle_max_rad = 0.6; c->outer_loop.xy.u_z_min = 1.0;
    c->outer_loop.observer_method = QA_DISC_EULER;
    for (i = 0; i < 3; i++) {
        c->outer_loop.obs[i].r = 1; c->obs_att[i].r = 1;
        c->outer_loop.obs[i].lambda[0] = 8000; c->outer_loop.obs[i].lambda[1] = 1200; c->outer_loop.obs[i].lambda[2] = 60;
        c->obs_att[i].lambda[0] = 216000; c->obs_att[i].lambda[1] = 10800; c->obs_att[i].lambda[2] = 180;
        c->att[i].k0 = 400; c->att[i].k1 = 40; c->att[i].tau_max = 200;
        c->ct_att[i].k1 = 150; c->ct_att[i].k2 = 50; c->ct_att[i].k3 = 230; c->ct_att[i].k4 = 110;
        c->ct_att[i].nu_max = 300; c->ct_att[i].out_max = 500;
    }
    c->observer_init_from_state = 1;
    c->ct_rate_source = QA_RATE_TRUE; c->red_L_pos = 20; c->red_L_att = 3000;
}

static double rel(double a, double b)
{
    double d = fabs(a - b), s = fabs(b) > 1e-300 ? fabs(b) : 1.0;
    return d / s;
}

static void test_kernels(void)
{
    qa_real x[QA_SIM_BLOCK], sn[QA_SIM_BLOCK], cs[QA_SIM_BLOCK], at[QA_SIM_BLOCK];
    double worst_sc = 0, worst_at = 0;
    int k, l;
    for (k = 0; k < 20000; k++) {
        for (l = 0; l < QA_SIM_BLOCK; l++) {
            double u = (double)(k * QA_SIM_BLOCK + l) / (20000.0 * QA_SIM_BLOCK);
            x[l] = (qa_real)((k % 3 == 0) ? 40.0 * (u - 0.5) : (k % 3 == 1) ? 4e3 * (u - 0.5) : 1e-3 * (u - 0.5));
        }
        x[0] = (k == 0) ? (qa_real)3e5 : x[0]; /* beyond the reduction: libm */
        qa_sim_vsincos(x, sn, cs);
        qa_sim_vatan(x, at);
        for (l = 0; l < QA_SIM_BLOCK; l++) {
            double e = fabs((double)sn[l] - (double)QA_SIN(x[l])) + fabs((double)cs[l] - (double)QA_COS(x[l]));
            double ea = fabs((double)at[l] - (double)QA_ATAN(x[l])) / (fabs((double)QA_ATAN(x[l])) + 1e-300);
            if (e > worst_sc) worst_sc = e;
            if (ea > worst_at) worst_at = ea;
        }
    }
    printf("  sin/cos: worst absolute difference from libm %.2e; atan: worst relative %.2e\n", worst_sc, worst_at);
    CHECK(worst_sc <= 8.0 * (double)QA_EPS);
    CHECK(worst_at <= 8.0 * (double)QA_EPS);
}

static void test_batch_equals_scalar(void)
{
    static qa_sim_config c[NV];
    qa_sim_summary simd[NV], ref;
    double worst = 0;
    int i;
    for (i = 0; i < NV; i++) {
        base_config(&c[i]);
        c[i].plant.mass_kg = 0.9 + 0.02 * i;              /* model error differs per vehicle */
        c[i].plant.dist[2].phase[0] = 0.1 * i;            /* a sine not shared by the block */
        c[i].x0[3] = (i == 3) ? 3.0 : 0.0;                /* ψ error beyond π: the wrap */
    }
    c[5].attitude = QA_ATT_CT;                            /* scalar path */
    c[7].reference.seg[0].amp[0] = 2.0;                   /* reference not shared */
    c[8].reference.seg[0].kind = QA_REF_CIRCLE;           /* circle and yaw sine, per lane */
    c[8].reference.seg[0].radius = 1.0; c[8].reference.seg[0].omega = 0.8; c[8].reference.seg[0].phase0 = 0.3;
    c[8].reference.seg[0].p0[2] = 1.0; c[8].reference.seg[0].yaw_amp = 0.2; c[8].reference.seg[0].yaw_freq = 0.5;
    c[11].reference.count = 2;                            /* take-off (§8 polynomial), then Lissajous */
    c[11].reference.seg[1] = c[11].reference.seg[0];
    c[11].reference.seg[1].t_begin = 1.5;
    memset(&c[11].reference.seg[0], 0, sizeof c[11].reference.seg[0]);
    c[11].reference.seg[0].kind = QA_REF_POLY; c[11].reference.seg[0].duration = 1.5;
    c[11].reference.seg[0].p0[0] = 0.2; c[11].reference.seg[0].p1[2] = 1.0;
    c[9].outer_loop.xy.angle_max_rad = 0.05;                         /* angle saturation */
    c[10].obs_att[0].lambda[0] = 1e9; c[10].obs_att[0].lambda[1] = 3e6; c[10].obs_att[0].lambda[2] = 3000;
    CHECK(qa_sim_simd_eligible(&c[0]) && !qa_sim_simd_eligible(&c[5]) && qa_sim_simd_eligible(&c[11]));
    CHECK(qa_sim_run_batch_simd(c, NV, simd) == qa_sim_run(&c[10], 0, 0, &ref));
    for (i = 0; i < NV; i++) {
        CHECK(qa_sim_run(&c[i], 0, 0, &ref) == ref.status);
        CHECK(simd[i].status == ref.status);
        CHECK(simd[i].steps == ref.steps && simd[i].diverged == ref.diverged);
        CHECK(simd[i].thrust_saturated_steps == ref.thrust_saturated_steps);
        CHECK(simd[i].angle_saturated_steps == ref.angle_saturated_steps);
        CHECK(simd[i].torque_saturated_steps == ref.torque_saturated_steps);
        if (rel(simd[i].position_error_rms_m, ref.position_error_rms_m) > worst) worst = rel(simd[i].position_error_rms_m, ref.position_error_rms_m);
        if (rel(simd[i].max_position_error_m, ref.max_position_error_m) > worst) worst = rel(simd[i].max_position_error_m, ref.max_position_error_m);
        if (rel(simd[i].orientation_error_rms_rad, ref.orientation_error_rms_rad) > worst) worst = rel(simd[i].orientation_error_rms_rad, ref.orientation_error_rms_rad);
        if (rel(simd[i].thrust_rms_n, ref.thrust_rms_n) > worst) worst = rel(simd[i].thrust_rms_n, ref.thrust_rms_n);
        if (rel(simd[i].torque_rms, ref.torque_rms) > worst) worst = rel(simd[i].torque_rms, ref.torque_rms);
        if (ref.diverged) CHECK(simd[i].diverged_at_s == ref.diverged_at_s);
    }
    printf("  batch vs qa_sim_run: worst relative summary difference %.2e\n", worst);
    /* double: round-off carried through 4,000 closed-loop steps; single: the same ulp-level
     * differences of sin, cos and atan at ε = 1.2e-7 grow to ~1e-3 in the RMS figures */
    CHECK(worst <= (QA_TEST_SINGLE ? 1e-2 : 1e-10));
}

int main(void)
{
    test_kernels();
    test_batch_equals_scalar();
    TEST_MAIN_END();
}
