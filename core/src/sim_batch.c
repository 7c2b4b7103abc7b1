/* Data-parallel batch of the paper closed loop (ADRC position loop + attitude ADRC, forward
 * Euler plant): the operations of qa_sim_run in the same order, on QA_SIM_BLOCK vehicles
 * at a time in structure-of-arrays form, so that every per-vehicle loop below is a plain
 * loop over lanes that the compiler turns into SIMD. sin, cos and atan of the state and
 * of the angle references are the polynomial kernels here (accurate to a few units in
 * the last place, see vsincos and vatan); everything else is the scalar path's arithmetic,
 * term for term. Host builds only: the embedded build keeps the scalar qa_sim_run. */
#include <string.h>
#include "quadadrc/sim.h"

#define W QA_SIM_BLOCK
#define BIG QA_R(1e9)            /* the control laws' input clamp (control.c) */
#define OBS_LIMIT QA_R(1e15)     /* the observer state clamp (gpio.c) */
#define TRIG_LIMIT QA_R(1e5)     /* |x| beyond this: libm (the reduction below is exact to here) */
#define TWO_OVER_PI QA_R(0.6366197723675814)
#if defined(QUADADRC_FLOAT) && QUADADRC_FLOAT
#define ATAN_LIMIT QA_R(1e18)    /* |x| beyond this: libm (1 + x² would overflow) */
#define ROUND_MAGIC QA_R(12582912.0)          /* 1.5·2^23: (x + M) − M rounds x to an integer */
/* π/2 = PIO2_A + PIO2_B + PIO2_C: PIO2_A has 8 significant bits, so n·PIO2_A is exact */
#define PIO2_A QA_R(1.5703125)
#define PIO2_B QA_R(0.0004838267923332751)
#define REDUCE(x, n) ((((x) - (n) * PIO2_A) - (n) * PIO2_B) - (n) * QA_R(2.5633440682570896e-12))
#else
#define ATAN_LIMIT QA_R(1e150)
#define ROUND_MAGIC QA_R(6755399441055744.0)  /* 1.5·2^52 */
/* π/2 = PIO2_A + PIO2_B (+ 2.7e-24): PIO2_A has 24 significant bits, so n·PIO2_A is exact */
#define PIO2_A QA_R(1.5707963705062866)
#define PIO2_B QA_R(-4.3711390001862426e-08)
#define REDUCE(x, n) (((x) - (n) * PIO2_A) - (n) * PIO2_B)
#endif

/* sin and cos of W angles. x = n π/2 + r with |r| <= π/4 (Cody–Waite), then the Taylor
 * series of sin r to r^17 and of cos r to r^16, whose truncation errors (< 1e-19) are below
 * double round-off on |r| <= π/4; the quadrant n mod 4 picks ±sin r or ±cos r. */
static void vsincos(const qa_real *restrict x, qa_real *restrict sn, qa_real *restrict cs)
{
    int l;
    for (l = 0; l < W; l++) {
        qa_real xl = (QA_FABS(x[l]) <= TRIG_LIMIT) ? x[l] : QA_R(0.0);
        qa_real n = (xl * TWO_OVER_PI + ROUND_MAGIC) - ROUND_MAGIC;
        qa_real r = REDUCE(xl, n);
        qa_real z = r * r;
        qa_real ps = QA_R(1.0) / QA_R(355687428096000.0);
        qa_real pc = QA_R(1.0) / QA_R(20922789888000.0);
        qa_real f = n - QA_R(4.0) * ((n * QA_R(0.25) + ROUND_MAGIC) - ROUND_MAGIC); /* n mod 4 in −2..2 */
        qa_real sr, cr, sw_s, sw_c;
        ps = ps * z - QA_R(1.0) / QA_R(1307674368000.0);
        ps = ps * z + QA_R(1.0) / QA_R(6227020800.0);
        ps = ps * z - QA_R(1.0) / QA_R(39916800.0);
        ps = ps * z + QA_R(1.0) / QA_R(362880.0);
        ps = ps * z - QA_R(1.0) / QA_R(5040.0);
        ps = ps * z + QA_R(1.0) / QA_R(120.0);
        ps = ps * z - QA_R(1.0) / QA_R(6.0);
        sr = r + r * z * ps;
        pc = pc * z - QA_R(1.0) / QA_R(87178291200.0);
        pc = pc * z + QA_R(1.0) / QA_R(479001600.0);
        pc = pc * z - QA_R(1.0) / QA_R(3628800.0);
        pc = pc * z + QA_R(1.0) / QA_R(40320.0);
        pc = pc * z - QA_R(1.0) / QA_R(720.0);
        pc = pc * z + QA_R(1.0) / QA_R(24.0);
        cr = (QA_R(1.0) - QA_R(0.5) * z) + z * z * pc;
        /* quadrant 0: (sr, cr), 1: (cr, −sr), 2 (f = ±2): (−sr, −cr), 3 (f = −1): (−cr, sr) */
        sw_s = (f * f == QA_R(1.0)) ? cr : sr;
        sw_c = (f * f == QA_R(1.0)) ? sr : cr;
        sw_s = (f < QA_R(-0.5)) ? -sw_s : sw_s;
        sn[l] = (f > QA_R(1.5)) ? -sw_s : sw_s;
        sw_c = (f > QA_R(0.5)) ? -sw_c : sw_c;
        cs[l] = (f < QA_R(-1.5)) ? -sw_c : sw_c;
    }
    for (l = 0; l < W; l++)
        if (!(QA_FABS(x[l]) <= TRIG_LIMIT)) { sn[l] = QA_SIN(x[l]); cs[l] = QA_COS(x[l]); }
}

/* atan of W values: three halvings atan x = 2 atan(x / (1 + sqrt(1 + x²))) bring |x| below
 * tan(π/16) ≈ 0.199, where the Taylor series to x^25 is exact to double round-off. */
static void vatan(const qa_real *restrict x, qa_real *restrict y)
{
    int l;
    for (l = 0; l < W; l++) {
        qa_real t = (QA_FABS(x[l]) <= ATAN_LIMIT) ? x[l] : QA_R(0.0);
        qa_real z, p;
        t = t / (QA_R(1.0) + QA_SQRT(QA_R(1.0) + t * t));
        t = t / (QA_R(1.0) + QA_SQRT(QA_R(1.0) + t * t));
        t = t / (QA_R(1.0) + QA_SQRT(QA_R(1.0) + t * t));
        z = t * t;
        p = QA_R(1.0) / QA_R(25.0);
        p = p * z - QA_R(1.0) / QA_R(23.0);
        p = p * z + QA_R(1.0) / QA_R(21.0);
        p = p * z - QA_R(1.0) / QA_R(19.0);
        p = p * z + QA_R(1.0) / QA_R(17.0);
        p = p * z - QA_R(1.0) / QA_R(15.0);
        p = p * z + QA_R(1.0) / QA_R(13.0);
        p = p * z - QA_R(1.0) / QA_R(11.0);
        p = p * z + QA_R(1.0) / QA_R(9.0);
        p = p * z - QA_R(1.0) / QA_R(7.0);
        p = p * z + QA_R(1.0) / QA_R(5.0);
        p = p * z - QA_R(1.0) / QA_R(3.0);
        y[l] = QA_R(8.0) * (t + t * z * p);
    }
    for (l = 0; l < W; l++)
        if (!(QA_FABS(x[l]) <= ATAN_LIMIT)) y[l] = QA_ATAN(x[l]);
}

void qa_sim_vsincos(const qa_real x[QA_SIM_BLOCK], qa_real sn[QA_SIM_BLOCK], qa_real cs[QA_SIM_BLOCK])
{
    vsincos(x, sn, cs);
}

void qa_sim_vatan(const qa_real x[QA_SIM_BLOCK], qa_real y[QA_SIM_BLOCK])
{
    vatan(x, y);
}

/* One r = 1 observer (n = 3) per lane: x̂ <- ad x̂ + bd u + ld y, as qa_gpio_step. */
typedef struct {
    qa_real ad[9][W], bd[3][W], ld[3][W], x[3][W];
} obs_lanes;

typedef struct {
    const qa_sim_config *cfg[W];
    int ref_shared;                               /* every lane has the same reference */
    int sine_shared[QA_CH_N][QA_DIST_SINES];      /* every lane has the same (ω, phase) */
    int sine_used[QA_CH_N][QA_DIST_SINES];        /* some lane has amp != 0 */
    int sine_same[QA_CH_N][QA_DIST_SINES];        /* first shared sine with the same (ω, phase) */
    /* outer and attitude laws */
    qa_real zm[W], k0z[W], k1z[W], fmin[W], fmax[W], tilt[W];
    qa_real k0[2][W], k1[2][W], amax[W], uzmin[W];
    qa_real ak0[3][W], ak1[3][W], tmax[3][W];
    obs_lanes obs[6];                             /* x, y, z, then ψ, θ, φ errors */
    /* plant */
    qa_real mass[W], g[W], gyro_num[3][W], gyro_den[3][W];
    qa_real dconst[QA_CH_N][W], dslope[QA_CH_N][W], ddrag[QA_CH_N][W];
    qa_real damp[QA_CH_N][QA_DIST_SINES][W];
    qa_real s[QA_STATE_N][W];
    /* reference sample, per lane */
    qa_real rp[3][W], rv[3][W], ra[3][W], ryaw[W];
    /* summary accumulators */
    qa_real acc_e2[W], acc_o2[W], acc_f2[W], acc_t2[W], max_e[W], diverged_at[W];
    /* counters and flags as reals (exact integers to 2^53 in double, 2^24 in float): the
     * compiler vectorises a loop whose lanes are all of one type */
    qa_real active[W], steps[W], n_stat[W], sat_f[W], sat_a[W], sat_t[W];
} block;

static void copy_obs(obs_lanes *o, int l, const qa_gpio *g)
{
    int i, j;
    for (i = 0; i < 3; i++) {
        for (j = 0; j < 3; j++) o->ad[i * 3 + j][l] = g->ad[i * QA_GPIO_MAX_N + j];
        o->bd[i][l] = g->bd[i];
        o->ld[i][l] = g->ld[i];
        o->x[i][l] = g->x[i];
    }
}

/* lane l of the block from configuration c (the initial state of qa_sim_run's init_memory) */
static void load_lane(block *b, int l, const qa_sim_config *c)
{
    qa_outer outer;
    qa_outer_params op;
    qa_gpio att;
    int i, k;
    b->cfg[l] = c;
    op = c->outer_loop;
    op.k_psi = 0;
    op.yaw_rate_max = 0;
    qa_outer_init(&outer, &op, &c->x0[QA_S_X], &c->x0[QA_S_VX]);
    if (!c->observer_init_from_state) {
        qa_real zero[QA_GPIO_MAX_N] = {0};
        for (i = 0; i < 3; i++) qa_gpio_set_state(&outer.obs[i], zero);
    }
    for (i = 0; i < 3; i++) {
        copy_obs(&b->obs[i], l, &outer.obs[i]);
        qa_gpio_init(&att, c->obs_att[i].r, c->obs_att[i].lambda, c->outer_loop.period_s, c->outer_loop.observer_method);
        copy_obs(&b->obs[3 + i], l, &att);
        b->ak0[i][l] = c->att[i].k0; b->ak1[i][l] = c->att[i].k1; b->tmax[i][l] = c->att[i].tau_max;
    }
    b->zm[l] = c->outer_loop.z.mass_kg; b->k0z[l] = c->outer_loop.z.k0z; b->k1z[l] = c->outer_loop.z.k1z;
    b->fmin[l] = c->outer_loop.z.thrust_min_n; b->fmax[l] = c->outer_loop.z.thrust_max_n; b->tilt[l] = c->outer_loop.z.tilt_cos_min;
    for (i = 0; i < 2; i++) { b->k0[i][l] = c->outer_loop.xy.k0[i]; b->k1[i][l] = c->outer_loop.xy.k1[i]; }
    b->amax[l] = c->outer_loop.xy.angle_max_rad; b->uzmin[l] = c->outer_loop.xy.u_z_min;
    b->mass[l] = c->plant.mass_kg; b->g[l] = c->plant.g;
    /* §1 gyroscopic terms as (rate · rate · num) / den; without them the term is ±0 */
    b->gyro_num[0][l] = c->plant.gyroscopic ? c->plant.ixx - c->plant.iyy : QA_R(0.0);
    b->gyro_num[1][l] = c->plant.gyroscopic ? c->plant.izz - c->plant.ixx : QA_R(0.0);
    b->gyro_num[2][l] = c->plant.gyroscopic ? c->plant.iyy - c->plant.izz : QA_R(0.0);
    b->gyro_den[0][l] = c->plant.izz; b->gyro_den[1][l] = c->plant.iyy; b->gyro_den[2][l] = c->plant.ixx;
    for (i = 0; i < QA_CH_N; i++) {
        const qa_disturbance *d = &c->plant.dist[i];
        b->dconst[i][l] = d->constant; b->dslope[i][l] = d->slope; b->ddrag[i][l] = d->drag;
        for (k = 0; k < QA_DIST_SINES; k++) b->damp[i][k][l] = d->amp[k];
    }
    for (i = 0; i < QA_STATE_N; i++) b->s[i][l] = c->x0[i];
    b->acc_e2[l] = 0; b->acc_o2[l] = 0; b->acc_f2[l] = 0; b->acc_t2[l] = 0; b->max_e[l] = 0;
    b->diverged_at[l] = 0;
    b->active[l] = 1; b->steps[l] = 0; b->n_stat[l] = 0; b->sat_f[l] = 0; b->sat_a[l] = 0; b->sat_t[l] = 0;
}

static void find_shared(block *b)
{
    int l, ch, k;
    const qa_sim_config *c0 = b->cfg[0];
    b->ref_shared = 1;
    for (l = 1; l < W; l++)
        if (memcmp(&b->cfg[l]->reference, &c0->reference, sizeof c0->reference) != 0) b->ref_shared = 0;
    for (ch = 0; ch < QA_CH_N; ch++)
        for (k = 0; k < QA_DIST_SINES; k++) {
            b->sine_shared[ch][k] = 1;
            b->sine_used[ch][k] = 0;
            for (l = 0; l < W; l++) {
                const qa_disturbance *d = &b->cfg[l]->plant.dist[ch];
                if (d->freq[k] != c0->plant.dist[ch].freq[k] || d->phase[k] != c0->plant.dist[ch].phase[k])
                    b->sine_shared[ch][k] = 0;
                if (d->amp[k] != 0) b->sine_used[ch][k] = 1;
            }
        }
    /* the §7 defaults share sin t across four channels: evaluate each distinct sine once */
    for (ch = 0; ch < QA_CH_N * QA_DIST_SINES; ch++) {
        const qa_disturbance *d = c0->plant.dist;
        int j, c = ch / QA_DIST_SINES, i = ch % QA_DIST_SINES;
        b->sine_same[c][i] = ch;
        for (j = 0; j < ch && b->sine_shared[c][i]; j++)
            if (b->sine_shared[j / QA_DIST_SINES][j % QA_DIST_SINES] &&
                b->sine_used[j / QA_DIST_SINES][j % QA_DIST_SINES] &&
                d[j / QA_DIST_SINES].freq[j % QA_DIST_SINES] == d[c].freq[i] &&
                d[j / QA_DIST_SINES].phase[j % QA_DIST_SINES] == d[c].phase[i]) {
                b->sine_same[c][i] = j;
                break;
            }
    }
}

static void reference_lanes(block *b, qa_real t)
{
    qa_ref_sample r;
    int l, i;
    for (l = 0; l < W; l++) {
        if (l == 0 || !b->ref_shared) qa_reference_eval(&b->cfg[l]->reference, t, &r);
        for (i = 0; i < 3; i++) { b->rp[i][l] = r.pos[i]; b->rv[i][l] = r.vel[i]; b->ra[i][l] = r.acc[i]; }
        b->ryaw[l] = r.yaw;
    }
}

/* qa_gpio_step for r = 1 (finite inputs: the clamps keep every active lane finite) */
static void obs_step(obs_lanes *restrict o, const qa_real *restrict y, const qa_real *restrict u)
{
    qa_real xn[3][W];
    int i, l;
    for (i = 0; i < 3; i++)
        for (l = 0; l < W; l++) {
            qa_real s = o->bd[i][l] * u[l] + o->ld[i][l] * y[l];
            s += o->ad[i * 3 + 0][l] * o->x[0][l];
            s += o->ad[i * 3 + 1][l] * o->x[1][l];
            s += o->ad[i * 3 + 2][l] * o->x[2][l];
            /* gpio.c also zeroes a NaN here; an active lane has none (its state is bounded) */
            xn[i][l] = qa_clamp(s, -OBS_LIMIT, OBS_LIMIT);
        }
    for (i = 0; i < 3; i++)
        for (l = 0; l < W; l++) o->x[i][l] = xn[i][l];
}

/* the controls of one sample, per lane */
typedef struct {
    qa_real sps[W], cps[W], sth[W], cth[W], sph[W], cph[W];
    qa_real thrust[W], tau[3][W], u[3][W], e_att[3][W], theta_ref[W], phi_ref[W];
    qa_real sat_f[W], sat_a[W], sat_t[W]; /* 1 or 0 */
} controls;

/* qa_outer_step (eqs. (12), (23)–(25)) on every lane; advances the position observers */
static void outer_lanes(block *b, controls *u)
{
    qa_real uzg[W], ux[W], uy[W], a_th[W], a_ph[W], th[W], ph[W];
    int l;
    for (l = 0; l < W; l++) {
        qa_real vr = b->rv[2][l], uz, c, tilt, f, thrust, a;
        uz = b->ra[2][l] - b->k1z[l] * (b->obs[2].x[1][l] - vr) - b->k0z[l] * (b->s[QA_S_Z][l] - b->rp[2][l])
             - b->obs[2].x[2][l];
        uz = qa_clamp(uz, -BIG, BIG);
        tilt = u->cth[l] * u->cph[l];
        c = (tilt < b->tilt[l]) ? b->tilt[l] : tilt;
        f = b->zm[l] * uz / c;                                   /* eq. (12) */
        thrust = qa_clamp(f, b->fmin[l], b->fmax[l]);
        u->thrust[l] = thrust;
        u->sat_f[l] = (thrust != f) ? QA_R(1.0) : QA_R(0.0);
        u->u[2][l] = tilt * thrust / b->zm[l];
        ux[l] = b->ra[0][l] - b->k1[0][l] * (b->obs[0].x[1][l] - b->rv[0][l])
                - b->k0[0][l] * (b->s[QA_S_X][l] - b->rp[0][l]) - b->obs[0].x[2][l]; /* eq. (23) */
        uy[l] = b->ra[1][l] - b->k1[1][l] * (b->obs[1].x[1][l] - b->rv[1][l])
                - b->k0[1][l] * (b->s[QA_S_Y][l] - b->rp[1][l]) - b->obs[1].x[2][l];
        ux[l] = qa_clamp(ux[l], -BIG, BIG);
        uy[l] = qa_clamp(uy[l], -BIG, BIG);
        uzg[l] = (u->u[2][l] < b->uzmin[l]) ? b->uzmin[l] : u->u[2][l];
        a = (ux[l] * u->cps[l] + uy[l] * u->sps[l]) / uzg[l];
        a_th[l] = a;
        a_ph[l] = (ux[l] * u->sps[l] - uy[l] * u->cps[l]) / (uzg[l] * QA_SQRT(QA_R(1.0) + a * a));
    }
    vatan(a_th, th);                                             /* eq. (24) */
    vatan(a_ph, ph);                                             /* eq. (25) */
    for (l = 0; l < W; l++) {
        qa_real ths = qa_clamp(th[l], -b->amax[l], b->amax[l]);
        qa_real phs = qa_clamp(ph[l], -b->amax[l], b->amax[l]);
        u->sat_a[l] = (ths != th[l]) ? QA_R(1.0) : QA_R(0.0);
        u->sat_a[l] = (phs != ph[l]) ? QA_R(1.0) : u->sat_a[l];
        u->theta_ref[l] = ths;
        u->phi_ref[l] = phs;
        u->u[0][l] = ux[l];
        u->u[1][l] = uy[l];
    }
    for (l = 0; l < W; l++)
        if (u->sat_a[l] != 0) { /* eq. (13) at the saturated angles: rare, scalar */
            qa_real ta = QA_TAN(u->theta_ref[l]), tb = QA_TAN(u->phi_ref[l]) / QA_COS(u->theta_ref[l]);
            u->u[0][l] = uzg[l] * (u->cps[l] * ta + u->sps[l] * tb);
            u->u[1][l] = uzg[l] * (u->sps[l] * ta - u->cps[l] * tb);
        }
    obs_step(&b->obs[0], b->s[QA_S_X], u->u[0]);
    obs_step(&b->obs[1], b->s[QA_S_Y], u->u[1]);
    obs_step(&b->obs[2], b->s[QA_S_Z], u->u[2]);
}

/* eq. (32) on every lane, errors η − η* with ψ wrapped */
static void attitude_lanes(block *b, controls *u)
{
    const qa_real two_pi = QA_R(2.0) * QA_PI;
    int i, l;
    for (l = 0; l < W; l++) {
        qa_real e = b->s[QA_S_PSI][l] - b->ryaw[l];
        e = (e > QA_PI) ? e - two_pi : e;
        e = (e <= -QA_PI) ? e + two_pi : e;
        u->e_att[0][l] = e;
        u->e_att[1][l] = b->s[QA_S_THETA][l] - u->theta_ref[l];
        u->e_att[2][l] = b->s[QA_S_PHI][l] - u->phi_ref[l];
    }
    for (l = 0; l < W; l++) /* what qa_wrap_pi would still do (|e| beyond 3π) */
        if (!(u->e_att[0][l] <= QA_PI && u->e_att[0][l] > -QA_PI)) u->e_att[0][l] = qa_wrap_pi(u->e_att[0][l]);
    for (l = 0; l < W; l++) u->sat_t[l] = 0;
    for (i = 0; i < 3; i++)
        for (l = 0; l < W; l++) {
            qa_real tau = -b->ak1[i][l] * b->obs[3 + i].x[1][l] - b->ak0[i][l] * u->e_att[i][l]
                          - b->obs[3 + i].x[2][l];
            u->tau[i][l] = qa_clamp(tau, -b->tmax[i][l], b->tmax[i][l]);
            u->sat_t[l] = (QA_FABS(u->tau[i][l]) >= b->tmax[i][l]) ? QA_R(1.0) : u->sat_t[l];
        }
}

static void statistics(block *b, const controls *u, int in_window)
{
    const qa_real window = in_window ? QA_R(1.0) : QA_R(0.0);
    int l;
    for (l = 0; l < W; l++) {
        qa_real ex = b->s[0][l] - b->rp[0][l], ey = b->s[1][l] - b->rp[1][l], ez = b->s[2][l] - b->rp[2][l];
        qa_real e2 = ex * ex + ey * ey + ez * ez;
        qa_real o2 = u->e_att[0][l] * u->e_att[0][l] + u->e_att[1][l] * u->e_att[1][l]
                     + u->e_att[2][l] * u->e_att[2][l];
        qa_real t2 = u->tau[0][l] * u->tau[0][l] + u->tau[1][l] * u->tau[1][l] + u->tau[2][l] * u->tau[2][l];
        qa_real e = QA_SQRT(e2);
        qa_real on = window * b->active[l];
        b->acc_e2[l] += (on != 0) ? e2 : QA_R(0.0);
        b->acc_o2[l] += (on != 0) ? o2 : QA_R(0.0);
        b->acc_f2[l] += (on != 0) ? u->thrust[l] * u->thrust[l] : QA_R(0.0);
        b->acc_t2[l] += (on != 0) ? t2 : QA_R(0.0);
        e = (on != 0) ? e : QA_R(0.0);
        b->max_e[l] = (e > b->max_e[l]) ? e : b->max_e[l];
        b->n_stat[l] += on;
        b->sat_f[l] += b->active[l] * u->sat_f[l];
        b->sat_a[l] += b->active[l] * u->sat_a[l];
        b->sat_t[l] += b->active[l] * u->sat_t[l];
    }
}

/* ξ of eqs. (1)–(4) and §7 at time t; sv holds sin(ω t + phase) per channel and sine */
static void plant_euler(block *b, const controls *u, qa_real t, qa_real dt)
{
    qa_real sv[QA_CH_N][QA_DIST_SINES][W], ds[QA_STATE_N][W];
    int ch, k, l, i;
    for (ch = 0; ch < QA_CH_N; ch++)
        for (k = 0; k < QA_DIST_SINES; k++) {
            if (!b->sine_used[ch][k]) {
                for (l = 0; l < W; l++) sv[ch][k][l] = 0;
            } else if (b->sine_shared[ch][k]) {
                const qa_disturbance *d = &b->cfg[0]->plant.dist[ch];
                int same = b->sine_same[ch][k];
                qa_real v = (same < ch * QA_DIST_SINES + k) ? sv[same / QA_DIST_SINES][same % QA_DIST_SINES][0]
                                                            : QA_SIN(d->freq[k] * t + d->phase[k]);
                for (l = 0; l < W; l++) sv[ch][k][l] = v;
            } else {
                for (l = 0; l < W; l++) {
                    const qa_disturbance *d = &b->cfg[l]->plant.dist[ch];
                    sv[ch][k][l] = QA_SIN(d->freq[k] * t + d->phase[k]);
                }
            }
        }
    for (l = 0; l < W; l++) {
        qa_real xi[QA_CH_N], a = u->thrust[l] / b->mass[l];
        qa_real dpsi = b->s[QA_S_DPSI][l], dth = b->s[QA_S_DTHETA][l], dphi = b->s[QA_S_DPHI][l];
        for (ch = 0; ch < QA_CH_N; ch++) {
            qa_real v = b->dconst[ch][l] + b->dslope[ch][l] * t - b->ddrag[ch][l] * b->s[QA_S_VX + ch][l];
            for (k = 0; k < QA_DIST_SINES; k++) v += b->damp[ch][k][l] * sv[ch][k][l];
            xi[ch] = v;
        }
        xi[QA_CH_Z] -= b->g[l];
        xi[QA_CH_PSI] += dth * dphi * b->gyro_num[0][l] / b->gyro_den[0][l];
        xi[QA_CH_THETA] += dphi * dpsi * b->gyro_num[1][l] / b->gyro_den[1][l];
        xi[QA_CH_PHI] += dth * dpsi * b->gyro_num[2][l] / b->gyro_den[2][l];
        for (i = 0; i < 6; i++) ds[i][l] = b->s[6 + i][l];
        ds[QA_S_VX][l] = a * (u->cps[l] * u->sth[l] * u->cph[l] + u->sps[l] * u->sph[l]) + xi[QA_CH_X]; /* (1) */
        ds[QA_S_VY][l] = a * (u->sps[l] * u->sth[l] * u->cph[l] - u->cps[l] * u->sph[l]) + xi[QA_CH_Y]; /* (2) */
        ds[QA_S_VZ][l] = a * u->cth[l] * u->cph[l] + xi[QA_CH_Z];                                       /* (3) */
        for (i = 0; i < 3; i++) ds[QA_S_DPSI + i][l] = u->tau[i][l] + xi[QA_CH_PSI + i];               /* (4) */
    }
    for (i = 0; i < QA_STATE_N; i++)
        for (l = 0; l < W; l++) b->s[i][l] += dt * ds[i][l];
}

static void attitude_trig(const block *b, controls *u)
{
    vsincos(b->s[QA_S_PSI], u->sps, u->cps);
    vsincos(b->s[QA_S_THETA], u->sth, u->cth);
    vsincos(b->s[QA_S_PHI], u->sph, u->cph);
}

/* 1 while some lane is still flying; lanes whose state left the bounds stop here */
static int check_lanes(block *b, qa_real t_next)
{
    qa_real bad[W];
    int i, l, any = 0;
    for (l = 0; l < W; l++) bad[l] = 0;
    for (i = 0; i < QA_STATE_N; i++) /* state_ok of sim.c: false for NaN, ±inf and |v| > 1e6 */
        for (l = 0; l < W; l++) bad[l] = (QA_FABS(b->s[i][l]) <= QA_R(1e6)) ? bad[l] : QA_R(1.0);
    for (l = 0; l < W; l++) {
        if (b->active[l] != 0 && bad[l] != 0) { b->active[l] = 0; b->diverged_at[l] = t_next; }
        if (b->active[l] == 0) for (i = 0; i < QA_STATE_N; i++) b->s[i][l] = 0; /* keep dead lanes finite */
        any |= (b->active[l] != 0);
    }
    return any;
}

static void run_block(block *b, const qa_sim_config *c)
{
    long n_steps = qa_multiple_of(c->duration_s, c->outer_loop.period_s), n_sub = qa_multiple_of(c->outer_loop.period_s, c->dt_s);
    long k, j;
    controls u;
    int l;
    find_shared(b);
    for (k = 0; k <= n_steps; k++) {
        qa_real t = (qa_real)k * c->outer_loop.period_s;
        reference_lanes(b, t);
        attitude_trig(b, &u);
        outer_lanes(b, &u);
        attitude_lanes(b, &u);
        statistics(b, &u, t >= c->transient_s - QA_R(1e-9));
        if (k == n_steps) break;
        obs_step(&b->obs[3], u.e_att[0], u.tau[0]);
        obs_step(&b->obs[4], u.e_att[1], u.tau[1]);
        obs_step(&b->obs[5], u.e_att[2], u.tau[2]);
        for (j = 0; j < n_sub; j++) {
            if (j > 0) attitude_trig(b, &u);
            plant_euler(b, &u, t + (qa_real)j * c->dt_s, c->dt_s);
        }
        for (l = 0; l < W; l++) b->steps[l] += b->active[l];
        if (!check_lanes(b, t + c->outer_loop.period_s)) break;
    }
}

int qa_sim_simd_eligible(const qa_sim_config *c)
{
    int i;
    if (qa_sim_check(c) != QA_OK) return 0;
    if (c->outer != QA_OUTER_ADRC || c->attitude != QA_ATT_ADRC || c->integrator != QA_INT_EULER) return 0;
    if (c->outer_loop.estimator_form != QA_FORM_PREDICTOR || c->outer_loop.observer_input != QA_OBS_INPUT_COMMANDED ||
        c->outer_loop.inner_lag_s != 0)
        return 0; /* the block implements the paper's loop */
    for (i = 0; i < 3; i++)
        if (c->outer_loop.obs[i].r != 1 || c->obs_att[i].r != 1) return 0;
    return 1;
}

/* vehicles that can share a block: the same step counts and statistics window */
static int same_timing(const qa_sim_config *a, const qa_sim_config *b)
{
    return a->dt_s == b->dt_s && a->outer_loop.period_s == b->outer_loop.period_s && a->duration_s == b->duration_s &&
           a->transient_s == b->transient_s;
}

static void write_summary(const block *b, int l, qa_sim_summary *sum)
{
    qa_real n = (qa_real)b->n_stat[l];
    sum->status = QA_OK;
    sum->samples = 0;
    sum->steps = (int)b->steps[l];
    sum->diverged = (b->active[l] == 0);
    sum->diverged_at_s = b->diverged_at[l];
    sum->max_position_error_m = b->max_e[l];
    sum->thrust_saturated_steps = (int)b->sat_f[l];
    sum->angle_saturated_steps = (int)b->sat_a[l];
    sum->torque_saturated_steps = (int)b->sat_t[l];
    sum->position_error_rms_m = 0; sum->orientation_error_rms_rad = 0;
    sum->thrust_rms_n = 0; sum->torque_rms = 0;
    if (b->n_stat[l] > 0) {
        sum->position_error_rms_m = QA_SQRT(b->acc_e2[l] / n);
        sum->orientation_error_rms_rad = QA_SQRT(b->acc_o2[l] / n);
        sum->thrust_rms_n = QA_SQRT(b->acc_f2[l] / n);
        sum->torque_rms = QA_SQRT(b->acc_t2[l] / n);
    }
}

int qa_sim_run_batch_simd(const qa_sim_config *c, int n, qa_sim_summary *sums)
{
    block b;
    int i = 0, worst = QA_OK;
    if (!c || !sums) return QA_ERR_NULL;
    if (n < 0) return QA_ERR_PARAM;
    while (i < n) {
        int count = 0, l;
        while (i + count < n && count < W && qa_sim_simd_eligible(&c[i + count]) &&
               same_timing(&c[i], &c[i + count]))
            count++;
        if (count == 0) { /* not this stepper's configuration: the scalar path */
            int st = qa_sim_run(&c[i], 0, 0, &sums[i]);
            if (st != QA_OK && worst == QA_OK) worst = st;
            i++;
            continue;
        }
        for (l = 0; l < W; l++) load_lane(&b, l, &c[i + (l < count ? l : 0)]);
        run_block(&b, &c[i]);
        for (l = 0; l < count; l++) write_summary(&b, l, &sums[i + l]);
        i += count;
    }
    return worst;
}
