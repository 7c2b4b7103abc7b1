/* Data-parallel batch of the paper closed loop (ADRC position loop + attitude ADRC, forward
 * Euler plant): the operations of qa_sim_run in the same order, on QA_SIM_BLOCK vehicles
 * at a time in structure-of-arrays form, so that every per-vehicle loop below is a plain
 * loop over lanes that the compiler turns into SIMD. Every sin, cos and atan (state, angle
 * references, reference trajectory, disturbance sines) is a polynomial kernel here (within
 * about one unit in the last place of libm, see vsincos and vatan); the rest is the scalar
 * path's arithmetic, term for term. Rare cases (saturated angles, |ψ error| > 3π, dead
 * lanes, arguments beyond a kernel's primary range) are tested for the whole block at once
 * and only then handled. Host builds only: the embedded build keeps the scalar qa_sim_run. */
#include <stdint.h>
#include <string.h>
#include "quadadrc/sim.h"

#define W QA_SIM_BLOCK
#define BIG QA_R(1e9)            /* the control laws' input clamp (control.c) */
#define OBS_LIMIT QA_R(1e15)     /* the observer state clamp (gpio.c) */
#define TRIG_LIMIT QA_R(1e5)     /* |x| beyond this: libm (the reduction below is exact to here) */
#define TWO_OVER_PI QA_R(0.6366197723675814)
#if defined(QUADADRC_FLOAT) && QUADADRC_FLOAT
typedef int32_t lane_int;        /* a flag per lane, as wide as a real: one vector type per loop */
#define ROUND_MAGIC QA_R(12582912.0)          /* 1.5·2^23: (x + M) − M rounds x to an integer */
/* π/2 = PIO2_A + PIO2_B + PIO2_C: PIO2_A has 8 significant bits, so n·PIO2_A is exact */
#define PIO2_A QA_R(1.5703125)
#define PIO2_B QA_R(0.0004838267923332751)
#define REDUCE(x, n) ((((x) - (n) * PIO2_A) - (n) * PIO2_B) - (n) * QA_R(2.5633440682570896e-12))
#else
typedef int64_t lane_int;
#define ROUND_MAGIC QA_R(6755399441055744.0)  /* 1.5·2^52 */
/* π/2 = PIO2_A + PIO2_B (+ 2.7e-24): PIO2_A has 24 significant bits, so n·PIO2_A is exact */
#define PIO2_A QA_R(1.5707963705062866)
#define PIO2_B QA_R(-4.3711390001862426e-08)
#define REDUCE(x, n) (((x) - (n) * PIO2_A) - (n) * PIO2_B)
#endif

/* qa_clamp for lo <= hi (every use below: the configuration checks ensure it), NaN kept,
 * written as two selects the compiler turns into vector max and min */
static qa_real clamp(qa_real v, qa_real lo, qa_real hi)
{
    qa_real t = (v > hi) ? hi : v;
    return (t < lo) ? lo : t;
}

/* 1 when some lane's flag is set */
static int any_lane(const lane_int *f)
{
    lane_int a = 0;
    int l;
    for (l = 0; l < W; l++) a |= f[l];
    return a != 0;
}

/* fdlibm's k_sin.c and k_cos.c on |r| <= π/4 (z = r²): sin r to r^13, cos r to r^14,
 * minimax, error < 2^-58 */
static qa_real sin_kernel(qa_real r, qa_real z)
{
    qa_real p = QA_R(1.58969099521155010221e-10) * z - QA_R(2.50507602534068634195e-08);
    p = p * z + QA_R(2.75573137070700676789e-06);
    p = p * z - QA_R(1.98412698298579493134e-04);
    p = p * z + QA_R(8.33333333332248946124e-03);
    p = p * z - QA_R(1.66666666666666324348e-01);
    return r + r * z * p;
}

static qa_real cos_kernel(qa_real z)
{
    qa_real p = QA_R(-1.13596475577881948265e-11) * z + QA_R(2.08757232129817482790e-09);
    p = p * z - QA_R(2.75573143513906633035e-07);
    p = p * z + QA_R(2.48015872894767294178e-05);
    p = p * z - QA_R(1.38888888888741095749e-03);
    p = p * z + QA_R(4.16666666666666019037e-02);
    return (QA_R(1.0) - QA_R(0.5) * z) + z * z * p;
}

/* Cephes' atan.c on |t| <= 0.66: t + t z P(z)/Q(z), z = t² */
static qa_real atan_kernel(qa_real t)
{
    qa_real z = t * t, p, q;
    p = QA_R(-8.750608600031904122785e-1) * z - QA_R(1.615753718733365076637e1);
    p = p * z - QA_R(7.500855792314704667340e1);
    p = p * z - QA_R(1.228866684490136173410e2);
    p = p * z - QA_R(6.485021904942025371773e1);
    q = z + QA_R(2.485846490142306297962e1);
    q = q * z + QA_R(1.650270098316988542046e2);
    q = q * z + QA_R(4.328810604912902668951e2);
    q = q * z + QA_R(4.853903996359136964868e2);
    q = q * z + QA_R(1.945506571482613964425e2);
    return t + t * (z * p / q);
}

/* sin and cos of W angles: x = n π/2 + r with |r| <= π/4 (Cody–Waite), the kernels above,
 * and the quadrant n mod 4 picks ±sin r or ±cos r. */
static void vsincos(const qa_real *restrict x, qa_real *restrict sn, qa_real *restrict cs)
{
    lane_int big[W]; /* |x| > π/4, then |x| > TRIG_LIMIT */
    int l;
    for (l = 0; l < W; l++) big[l] = (QA_FABS(x[l]) <= QA_R(0.78539816339744830962)) ? 0 : 1;
    if (!any_lane(big)) { /* every |x| <= π/4 (attitude angles): n = 0, r = x, the same values */
        for (l = 0; l < W; l++) {
            qa_real z = x[l] * x[l];
            sn[l] = sin_kernel(x[l], z);
            cs[l] = cos_kernel(z);
        }
        return;
    }
    for (l = 0; l < W; l++) {
        qa_real xl = (QA_FABS(x[l]) <= TRIG_LIMIT) ? x[l] : QA_R(0.0);
        qa_real n = (xl * TWO_OVER_PI + ROUND_MAGIC) - ROUND_MAGIC;
        qa_real r = REDUCE(xl, n);
        qa_real z = r * r;
        qa_real f = n - QA_R(4.0) * ((n * QA_R(0.25) + ROUND_MAGIC) - ROUND_MAGIC); /* n mod 4 in −2..2 */
        qa_real sr = sin_kernel(r, z), cr = cos_kernel(z), sw_s, sw_c;
        /* quadrant 0: (sr, cr), 1: (cr, −sr), 2 (f = ±2): (−sr, −cr), 3 (f = −1): (−cr, sr) */
        sw_s = (f * f == QA_R(1.0)) ? cr : sr;
        sw_c = (f * f == QA_R(1.0)) ? sr : cr;
        sw_s = (f < QA_R(-0.5)) ? -sw_s : sw_s;
        sn[l] = (f > QA_R(1.5)) ? -sw_s : sw_s;
        sw_c = (f > QA_R(0.5)) ? -sw_c : sw_c;
        cs[l] = (f < QA_R(-1.5)) ? -sw_c : sw_c;
        big[l] = (QA_FABS(x[l]) <= TRIG_LIMIT) ? 0 : 1;
    }
    if (any_lane(big))
        for (l = 0; l < W; l++)
            if (big[l]) { sn[l] = QA_SIN(x[l]); cs[l] = QA_COS(x[l]); }
}

/* atan of W values as Cephes' atan.c: |x| > tan(3π/8) → π/2 + atan(−1/|x|), |x| > 0.66 →
 * π/4 + atan((|x| − 1)/(|x| + 1)), then the rational kernel (relative error 1.8e-16 on
 * [−10, 10]); one division for the reduction, one in the kernel. */
static void vatan(const qa_real *restrict x, qa_real *restrict y)
{
    const qa_real morebits = QA_R(6.123233995736765886130e-17); /* π/2 − (double)(π/2) */
    lane_int far[W];
    int l;
    for (l = 0; l < W; l++) far[l] = (QA_FABS(x[l]) <= QA_R(0.66)) ? 0 : 1;
    if (!any_lane(far)) { /* every |x| <= 0.66: no reduction (t = |x|), the same values */
        for (l = 0; l < W; l++) {
            qa_real r = atan_kernel(QA_FABS(x[l]));
            y[l] = (x[l] < QA_R(0.0)) ? -r : r;
        }
        return;
    }
    for (l = 0; l < W; l++) {
        qa_real ax = QA_FABS(x[l]);
        qa_real hi = (ax > QA_R(2.41421356237309504880)) ? QA_R(1.0) : QA_R(0.0);
        qa_real mid = (ax > QA_R(0.66)) ? QA_R(1.0) - hi : QA_R(0.0);
        qa_real num = (hi != 0) ? QA_R(-1.0) : ((mid != 0) ? ax - QA_R(1.0) : ax);
        qa_real den = (hi != 0) ? ax : ((mid != 0) ? ax + QA_R(1.0) : QA_R(1.0));
        qa_real y0 = (hi != 0) ? QA_R(1.57079632679489661923) : ((mid != 0) ? QA_R(0.78539816339744830962) : QA_R(0.0));
        qa_real mb = (hi != 0) ? morebits : ((mid != 0) ? QA_R(0.5) * morebits : QA_R(0.0));
        qa_real r = y0 + (atan_kernel(num / den) + mb);
        y[l] = (x[l] < QA_R(0.0)) ? -r : r;
    }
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
    int euler; /* every lane has Euler's pattern ad = [[·, ·, 0], [·, 1, ·], [·, 0, 1]], bd = (0, ·, 0) */
    qa_real limit; /* OBS_LIMIT, as data: with constant bounds GCC merges clamp's selects into blends */
} obs_lanes;

#define SHARED_TRIG (((4 + QA_CH_N * QA_DIST_SINES) + W - 1) / W * W) /* reference + sines, whole blocks */
#define SINE_UNUSED (-2)                                             /* no lane has amp != 0 */
#define SINE_PER_LANE (-1)                                           /* (ω, phase) differ by lane */

/* the controls of one sample, per lane */
typedef struct {
    qa_real sps[W], cps[W], sth[W], cth[W], sph[W], cph[W];
    qa_real thrust[W], tau[3][W], u[3][W], e_att[3][W], theta_ref[W], phi_ref[W];
    qa_real sat_f[W], sat_a[W], sat_t[W]; /* 1 or 0 */
} controls;

typedef struct {
    const qa_sim_config *cfg[W];
    int ref_shared;                               /* every lane has the same reference */
    /* §7 disturbance sines: slot[ch][k] is the index of sin(ω t + phase) in dsin (shared by
     * every lane, each distinct (ω, phase) once), SINE_PER_LANE (then in lsin) or SINE_UNUSED */
    int slot[QA_CH_N][QA_DIST_SINES], n_dsine;
    qa_real dfreq[QA_CH_N * QA_DIST_SINES], dphase[QA_CH_N * QA_DIST_SINES], dsin[QA_CH_N * QA_DIST_SINES];
    qa_real lsin[QA_CH_N][QA_DIST_SINES][W];
    /* outer and attitude laws */
    qa_real zm[W], k0z[W], k1z[W], fmin[W], fmax[W], tilt[W];
    qa_real k0[2][W], k1[2][W], amax[W], uzmin[W];
    qa_real ak0[3][W], ak1[3][W], tmax[3][W];
    obs_lanes obs[6];                             /* x, y, z, then ψ, θ, φ errors */
    /* plant */
    qa_real mass[W], g[W], gyro_num[3][W], gyro_den[3][W];
    int gyro_on[3];                               /* gyro_num != 0 in some lane */
    qa_real dconst[QA_CH_N][W], dslope[QA_CH_N][W], ddrag[QA_CH_N][W];
    qa_real damp[QA_CH_N][QA_DIST_SINES][W];
    qa_real s[QA_STATE_N][W];
    /* reference sample, per lane */
    qa_real rp[3][W], rv[3][W], ra[3][W], ryaw[W];
    controls u;
    /* summary accumulators */
    qa_real acc_e2[W], acc_o2[W], acc_f2[W], acc_t2[W], max_e2[W], diverged_at[W];
    /* counters and flags as reals (exact integers to 2^53 in double, 2^24 in float): the
     * compiler vectorises a loop whose lanes are all of one type */
    qa_real active[W], steps[W], n_stat[W], sat_f[W], sat_a[W], sat_t[W];
    int n_dead;                                   /* lanes no longer active */
    qa_real big;                                  /* BIG, as data (obs_lanes.limit) */
} block;

/* 1 when some lane of v is not 0 */
static int any_nonzero(const qa_real *v)
{
    lane_int f[W];
    int l;
    for (l = 0; l < W; l++) f[l] = (v[l] != 0) ? 1 : 0;
    return any_lane(f);
}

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

static void find_euler(obs_lanes *o)
{
    int l;
    o->limit = OBS_LIMIT;
    o->euler = 1;
    for (l = 0; l < W; l++)
        if (o->ad[2][l] != 0 || o->ad[4][l] != 1 || o->ad[7][l] != 0 || o->ad[8][l] != 1 || o->bd[0][l] != 0 ||
            o->bd[2][l] != 0)
            o->euler = 0;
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
    b->acc_e2[l] = 0; b->acc_o2[l] = 0; b->acc_f2[l] = 0; b->acc_t2[l] = 0; b->max_e2[l] = 0;
    b->diverged_at[l] = 0;
    b->active[l] = 1; b->steps[l] = 0; b->n_stat[l] = 0; b->sat_f[l] = 0; b->sat_a[l] = 0; b->sat_t[l] = 0;
}

static void find_shared(block *b)
{
    int l, ch, k, j;
    const qa_sim_config *c0 = b->cfg[0];
    b->ref_shared = 1;
    for (l = 1; l < W; l++)
        if (memcmp(&b->cfg[l]->reference, &c0->reference, sizeof c0->reference) != 0) b->ref_shared = 0;
    b->n_dsine = 0;
    for (ch = 0; ch < QA_CH_N; ch++)
        for (k = 0; k < QA_DIST_SINES; k++) {
            const qa_disturbance *d0 = &c0->plant.dist[ch];
            int shared = 1, used = 0;
            for (l = 0; l < W; l++) {
                const qa_disturbance *d = &b->cfg[l]->plant.dist[ch];
                if (d->freq[k] != d0->freq[k] || d->phase[k] != d0->phase[k]) shared = 0;
                if (d->amp[k] != 0) used = 1;
            }
            b->slot[ch][k] = !used ? SINE_UNUSED : !shared ? SINE_PER_LANE : b->n_dsine;
            if (b->slot[ch][k] != b->n_dsine) continue;
            /* the §7 defaults share sin t across four channels: each distinct sine once */
            for (j = 0; j < b->n_dsine; j++)
                if (b->dfreq[j] == d0->freq[k] && b->dphase[j] == d0->phase[k]) b->slot[ch][k] = j;
            if (b->slot[ch][k] == b->n_dsine) {
                b->dfreq[b->n_dsine] = d0->freq[k];
                b->dphase[b->n_dsine++] = d0->phase[k];
            }
        }
    for (l = 0; l < 6; l++) find_euler(&b->obs[l]);
    for (k = 0; k < 3; k++) b->gyro_on[k] = any_nonzero(b->gyro_num[k]);
    b->n_dead = 0;
    b->big = BIG;
}

/* the reference segment in force at t, and τ = t − its start (as qa_reference_eval) */
static const qa_ref_segment *active_segment(const qa_reference *r, qa_real t, qa_real *tau)
{
    int i = 0, n = (r->count > QA_REF_MAX_SEGMENTS) ? QA_REF_MAX_SEGMENTS : r->count;
    while (i + 1 < n && t >= r->seg[i + 1].t_begin) i++;
    *tau = t - r->seg[i].t_begin;
    return &r->seg[i];
}

/* the sin/cos arguments of a Lissajous (3) or circle (1) segment, then its yaw sine;
 * returns how many, or −1 for the other kinds (qa_reference_eval then) */
static int segment_args(const qa_ref_segment *g, qa_real tau, qa_real *arg, int stride)
{
    int i, n = 0;
    if (g->kind == QA_REF_LISSAJOUS)
        for (i = 0; i < 3; i++) arg[(n++) * stride] = g->freq[i] * tau + g->phase[i];
    else if (g->kind == QA_REF_CIRCLE)
        arg[(n++) * stride] = g->omega * tau + g->phase0;
    else
        return -1;
    if (g->yaw_amp != 0) arg[(n++) * stride] = g->yaw_freq * tau + g->yaw_phase;
    return n;
}

/* eval_segment of reference.c (§7, §8) from those sines and cosines: position, velocity,
 * acceleration and yaw, the terms in its order */
static void segment_sample(const qa_ref_segment *g, qa_real tau, const qa_real *sn, const qa_real *cs,
                           int stride, qa_ref_sample *o)
{
    int i, n = 3;
    for (i = 0; i < 3; i++) { o->pos[i] = g->p0[i]; o->vel[i] = 0; o->acc[i] = 0; }
    if (g->kind == QA_REF_LISSAJOUS) {
        for (i = 0; i < 3; i++) {
            qa_real w = g->freq[i], a = g->amp[i], s = sn[i * stride], c = cs[i * stride];
            o->pos[i] = g->offset[i] + a * s;
            o->vel[i] = a * w * c;
            o->acc[i] = -a * w * w * s;
        }
    } else {
        qa_real w = g->omega, r = g->radius, s = sn[0], c = cs[0];
        n = 1;
        o->pos[0] = g->p0[0] + r * c;  o->pos[1] = g->p0[1] + r * s;
        o->vel[0] = -r * w * s;        o->vel[1] = r * w * c;
        o->acc[0] = -r * w * w * c;    o->acc[1] = -r * w * w * s;
    }
    o->yaw = g->yaw0 + g->yaw_rate * tau;
    if (g->yaw_amp != 0) o->yaw += g->yaw_amp * sn[n * stride];
}

static void set_lane_reference(block *b, int l, const qa_ref_sample *r)
{
    int i;
    for (i = 0; i < 3; i++) { b->rp[i][l] = r->pos[i]; b->rv[i][l] = r->vel[i]; b->ra[i][l] = r->acc[i]; }
    b->ryaw[l] = r->yaw;
}

/* the reference of every lane at t when it differs by lane: its sines lane-parallel */
static void reference_per_lane(block *b, qa_real t)
{
    qa_real arg[4][W], sn[4][W], cs[4][W], tau[W];
    const qa_ref_segment *seg[W];
    int nr[W], l, k, most = 0;
    memset(arg, 0, sizeof arg);
    for (l = 0; l < W; l++) {
        seg[l] = active_segment(&b->cfg[l]->reference, t, &tau[l]);
        nr[l] = segment_args(seg[l], tau[l], &arg[0][l], W);
        most = (nr[l] > most) ? nr[l] : most;
    }
    for (k = 0; k < most; k++) vsincos(arg[k], sn[k], cs[k]);
    for (l = 0; l < W; l++) {
        qa_ref_sample r;
        if (nr[l] >= 0) segment_sample(seg[l], tau[l], &sn[0][l], &cs[0][l], W, &r);
        else qa_reference_eval(&b->cfg[l]->reference, t, &r);
        set_lane_reference(b, l, &r);
    }
}

/* the sines of the plant at t (dsin, lsin) and, with_ref, the reference sample of every
 * lane: the shared arguments (reference, distinct disturbance sines) packed into vectors */
static void step_trig(block *b, qa_real t, int with_ref)
{
    qa_real arg[SHARED_TRIG], sn[SHARED_TRIG], cs[SHARED_TRIG], tau = 0;
    const qa_ref_segment *seg = 0;
    int n_ref = 0, n, j, ch, k, l;
    if (with_ref && b->ref_shared) {
        seg = active_segment(&b->cfg[0]->reference, t, &tau);
        n_ref = segment_args(seg, tau, arg, 1);
    }
    n = (n_ref > 0) ? n_ref : 0;
    for (j = 0; j < b->n_dsine; j++) arg[n + j] = b->dfreq[j] * t + b->dphase[j];
    n += b->n_dsine;
    for (j = n; j < SHARED_TRIG; j++) arg[j] = 0;
    for (j = 0; j < n; j += W) vsincos(arg + j, sn + j, cs + j);
    for (j = 0; j < b->n_dsine; j++) b->dsin[j] = sn[(n_ref > 0 ? n_ref : 0) + j];
    for (ch = 0; ch < QA_CH_N; ch++)
        for (k = 0; k < QA_DIST_SINES; k++)
            if (b->slot[ch][k] == SINE_PER_LANE) {
                qa_real a[W], c[W];
                for (l = 0; l < W; l++) {
                    const qa_disturbance *d = &b->cfg[l]->plant.dist[ch];
                    a[l] = d->freq[k] * t + d->phase[k];
                }
                vsincos(a, b->lsin[ch][k], c);
            }
    if (!with_ref) return;
    if (b->ref_shared) {
        qa_ref_sample r;
        if (n_ref >= 0) segment_sample(seg, tau, sn, cs, 1, &r);
        else qa_reference_eval(&b->cfg[0]->reference, t, &r);
        for (l = 0; l < W; l++) set_lane_reference(b, l, &r);
    } else {
        reference_per_lane(b, t);
    }
}

/* qa_gpio_step for r = 1 (finite inputs: the clamps keep every active lane finite); with
 * Euler's pattern the products by 0 and 1 are left out (the same sums, exactly) */
static void obs_step(obs_lanes *restrict o, const qa_real *restrict y, const qa_real *restrict u)
{
    qa_real xn[3][W];
    int i, l;
    if (o->euler) {
        for (l = 0; l < W; l++) {
            qa_real x0 = o->x[0][l], x1 = o->x[1][l], x2 = o->x[2][l];
            qa_real s0 = (o->ld[0][l] * y[l] + o->ad[0][l] * x0) + o->ad[1][l] * x1;
            qa_real s1 = (((o->bd[1][l] * u[l] + o->ld[1][l] * y[l]) + o->ad[3][l] * x0) + x1) + o->ad[5][l] * x2;
            qa_real s2 = (o->ld[2][l] * y[l] + o->ad[6][l] * x0) + x2;
            o->x[0][l] = clamp(s0, -o->limit, o->limit);
            o->x[1][l] = clamp(s1, -o->limit, o->limit);
            o->x[2][l] = clamp(s2, -o->limit, o->limit);
        }
        return;
    }
    for (i = 0; i < 3; i++)
        for (l = 0; l < W; l++) {
            qa_real s = o->bd[i][l] * u[l] + o->ld[i][l] * y[l];
            s += o->ad[i * 3 + 0][l] * o->x[0][l];
            s += o->ad[i * 3 + 1][l] * o->x[1][l];
            s += o->ad[i * 3 + 2][l] * o->x[2][l];
            /* gpio.c also zeroes a NaN here; an active lane has none (its state is bounded) */
            xn[i][l] = clamp(s, -o->limit, o->limit);
        }
    for (i = 0; i < 3; i++)
        for (l = 0; l < W; l++) o->x[i][l] = xn[i][l];
}

/* qa_outer_step (eqs. (12), (23)–(25)) on every lane; advances the position observers */
static void outer_lanes(block *b, controls *u)
{
    qa_real uzg[W], ux[W], uy[W], a_th[W], a_ph[W], th[W], ph[W];
    int l;
    for (l = 0; l < W; l++) {
        qa_real vr = b->rv[2][l], uz, c, tilt, f, thrust, a;
        uz = b->ra[2][l] - b->k1z[l] * (b->obs[2].x[1][l] - vr) - b->k0z[l] * (b->s[QA_S_Z][l] - b->rp[2][l])
             - b->obs[2].x[2][l];
        uz = clamp(uz, -b->big, b->big);
        tilt = u->cth[l] * u->cph[l];
        c = (tilt < b->tilt[l]) ? b->tilt[l] : tilt;
        f = b->zm[l] * uz / c;                                   /* eq. (12) */
        thrust = clamp(f, b->fmin[l], b->fmax[l]);
        u->thrust[l] = thrust;
        u->sat_f[l] = (thrust != f) ? QA_R(1.0) : QA_R(0.0);
        u->u[2][l] = tilt * thrust / b->zm[l];
        ux[l] = b->ra[0][l] - b->k1[0][l] * (b->obs[0].x[1][l] - b->rv[0][l])
                - b->k0[0][l] * (b->s[QA_S_X][l] - b->rp[0][l]) - b->obs[0].x[2][l]; /* eq. (23) */
        uy[l] = b->ra[1][l] - b->k1[1][l] * (b->obs[1].x[1][l] - b->rv[1][l])
                - b->k0[1][l] * (b->s[QA_S_Y][l] - b->rp[1][l]) - b->obs[1].x[2][l];
        ux[l] = clamp(ux[l], -b->big, b->big);
        uy[l] = clamp(uy[l], -b->big, b->big);
        uzg[l] = (u->u[2][l] < b->uzmin[l]) ? b->uzmin[l] : u->u[2][l];
        a = (ux[l] * u->cps[l] + uy[l] * u->sps[l]) / uzg[l];
        a_th[l] = a;
        a_ph[l] = (ux[l] * u->sps[l] - uy[l] * u->cps[l]) / (uzg[l] * QA_SQRT(QA_R(1.0) + a * a));
    }
    vatan(a_th, th);                                             /* eq. (24) */
    vatan(a_ph, ph);                                             /* eq. (25) */
    for (l = 0; l < W; l++) {
        qa_real ths = clamp(th[l], -b->amax[l], b->amax[l]);
        qa_real phs = clamp(ph[l], -b->amax[l], b->amax[l]);
        u->sat_a[l] = (ths != th[l]) ? QA_R(1.0) : QA_R(0.0);
        u->sat_a[l] = (phs != ph[l]) ? QA_R(1.0) : u->sat_a[l];
        u->theta_ref[l] = ths;
        u->phi_ref[l] = phs;
        u->u[0][l] = ux[l];
        u->u[1][l] = uy[l];
    }
    if (any_nonzero(u->sat_a))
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
    lane_int far[W];
    int i, l;
    for (l = 0; l < W; l++) {
        qa_real e = b->s[QA_S_PSI][l] - b->ryaw[l];
        e = (e > QA_PI) ? e - two_pi : e;
        e = (e <= -QA_PI) ? e + two_pi : e;
        u->e_att[0][l] = e;
        u->e_att[1][l] = b->s[QA_S_THETA][l] - u->theta_ref[l];
        u->e_att[2][l] = b->s[QA_S_PHI][l] - u->phi_ref[l];
    }
    for (l = 0; l < W; l++) far[l] = (u->e_att[0][l] <= QA_PI && u->e_att[0][l] > -QA_PI) ? 0 : 1;
    if (any_lane(far)) /* what qa_wrap_pi would still do (|e| beyond 3π) */
        for (l = 0; l < W; l++)
            if (far[l]) u->e_att[0][l] = qa_wrap_pi(u->e_att[0][l]);
    for (l = 0; l < W; l++) u->sat_t[l] = 0;
    for (i = 0; i < 3; i++)
        for (l = 0; l < W; l++) {
            qa_real tau = -b->ak1[i][l] * b->obs[3 + i].x[1][l] - b->ak0[i][l] * u->e_att[i][l]
                          - b->obs[3 + i].x[2][l];
            u->tau[i][l] = clamp(tau, -b->tmax[i][l], b->tmax[i][l]);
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
        qa_real on = window * b->active[l];
        b->acc_e2[l] += (on != 0) ? e2 : QA_R(0.0);
        b->acc_o2[l] += (on != 0) ? o2 : QA_R(0.0);
        b->acc_f2[l] += (on != 0) ? u->thrust[l] * u->thrust[l] : QA_R(0.0);
        b->acc_t2[l] += (on != 0) ? t2 : QA_R(0.0);
        e2 = (on != 0) ? e2 : QA_R(0.0);
        b->max_e2[l] = (e2 > b->max_e2[l]) ? e2 : b->max_e2[l]; /* sqrt is monotonic: max √e2 = √max e2 */
        b->n_stat[l] += on;
        b->sat_f[l] += b->active[l] * u->sat_f[l];
        b->sat_a[l] += b->active[l] * u->sat_a[l];
        b->sat_t[l] += b->active[l] * u->sat_t[l];
    }
}

/* ξ of eqs. (1)–(4) and §7 at time t (its sines from step_trig), then one Euler step */
static void plant_euler(block *b, const controls *u, qa_real t, qa_real dt)
{
    static const int gyro_r1[3] = {QA_S_DTHETA, QA_S_DPHI, QA_S_DTHETA}, gyro_r2[3] = {QA_S_DPHI, QA_S_DPSI, QA_S_DPSI};
    qa_real xi[QA_CH_N][W];
    int ch, k, l, i;
    for (ch = 0; ch < QA_CH_N; ch++) {
        for (l = 0; l < W; l++)
            xi[ch][l] = b->dconst[ch][l] + b->dslope[ch][l] * t - b->ddrag[ch][l] * b->s[QA_S_VX + ch][l];
        for (k = 0; k < QA_DIST_SINES; k++) { /* amp 0 in a lane adds ±0: qa_disturbance_eval's skip */
            int slot = b->slot[ch][k];
            if (slot >= 0) {
                qa_real v = b->dsin[slot];
                for (l = 0; l < W; l++) xi[ch][l] += b->damp[ch][k][l] * v;
            } else if (slot == SINE_PER_LANE) {
                for (l = 0; l < W; l++) xi[ch][l] += b->damp[ch][k][l] * b->lsin[ch][k][l];
            }
        }
    }
    for (i = 0; i < 3; i++) /* §1 gyroscopic part of ξη; ±0 (skipped) when I_a = I_b in every lane */
        if (b->gyro_on[i])
            for (l = 0; l < W; l++)
                xi[QA_CH_PSI + i][l] += b->s[gyro_r1[i]][l] * b->s[gyro_r2[i]][l] * b->gyro_num[i][l] / b->gyro_den[i][l];
    for (l = 0; l < W; l++) {
        qa_real a = u->thrust[l] / b->mass[l];
        qa_real acc[QA_CH_N];
        xi[QA_CH_Z][l] -= b->g[l];
        acc[QA_CH_X] = a * (u->cps[l] * u->sth[l] * u->cph[l] + u->sps[l] * u->sph[l]) + xi[QA_CH_X][l]; /* (1) */
        acc[QA_CH_Y] = a * (u->sps[l] * u->sth[l] * u->cph[l] - u->cps[l] * u->sph[l]) + xi[QA_CH_Y][l]; /* (2) */
        acc[QA_CH_Z] = a * u->cth[l] * u->cph[l] + xi[QA_CH_Z][l];                                       /* (3) */
        for (i = 0; i < 3; i++) acc[QA_CH_PSI + i] = u->tau[i][l] + xi[QA_CH_PSI + i][l];               /* (4) */
        for (i = 0; i < 6; i++) b->s[i][l] += dt * b->s[6 + i][l];
        for (i = 0; i < 6; i++) b->s[6 + i][l] += dt * acc[i];
    }
}

static void attitude_trig(block *b)
{
    vsincos(b->s[QA_S_PSI], b->u.sps, b->u.cps);
    vsincos(b->s[QA_S_THETA], b->u.sth, b->u.cth);
    vsincos(b->s[QA_S_PHI], b->u.sph, b->u.cph);
}

/* 1 while some lane is still flying; lanes whose state left the bounds stop here */
static int check_lanes(block *b, qa_real t_next)
{
    lane_int bad[W];
    int i, l, any = 0;
    for (l = 0; l < W; l++) bad[l] = 0;
    for (i = 0; i < QA_STATE_N; i++) /* state_ok of sim.c: false for NaN, ±inf and |v| > 1e6 */
        for (l = 0; l < W; l++) bad[l] |= (QA_FABS(b->s[i][l]) <= QA_R(1e6)) ? 0 : 1;
    if (b->n_dead == 0 && !any_lane(bad)) return 1;
    b->n_dead = 0;
    for (l = 0; l < W; l++) {
        if (b->active[l] != 0 && bad[l]) { b->active[l] = 0; b->diverged_at[l] = t_next; }
        if (b->active[l] == 0) for (i = 0; i < QA_STATE_N; i++) b->s[i][l] = 0; /* keep dead lanes finite */
        any |= (b->active[l] != 0);
        b->n_dead += (b->active[l] == 0);
    }
    return any;
}

static void run_block(block *b, const qa_sim_config *c)
{
    long n_steps = qa_multiple_of(c->duration_s, c->outer_loop.period_s), n_sub = qa_multiple_of(c->outer_loop.period_s, c->dt_s);
    long k, j;
    int l;
    find_shared(b);
    for (k = 0; k <= n_steps; k++) {
        qa_real t = (qa_real)k * c->outer_loop.period_s;
        step_trig(b, t, 1);
        attitude_trig(b);
        outer_lanes(b, &b->u);
        attitude_lanes(b, &b->u);
        statistics(b, &b->u, t >= c->transient_s - QA_R(1e-9));
        if (k == n_steps) break;
        obs_step(&b->obs[3], b->u.e_att[0], b->u.tau[0]);
        obs_step(&b->obs[4], b->u.e_att[1], b->u.tau[1]);
        obs_step(&b->obs[5], b->u.e_att[2], b->u.tau[2]);
        for (j = 0; j < n_sub; j++) {
            qa_real tj = t + (qa_real)j * c->dt_s;
            if (j > 0) { attitude_trig(b); step_trig(b, tj, 0); }
            plant_euler(b, &b->u, tj, c->dt_s);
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
    sum->max_position_error_m = QA_SQRT(b->max_e2[l]);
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
