/* Sensing: xoshiro256** RNG, motion capture with latency/noise/drops, setpoint link with
 * latency/jitter/loss (see sensing.h for the models). */
#include "quadadrc/sensing.h"

#if defined(QUADADRC_FLOAT) && QUADADRC_FLOAT
#define SN_LOG logf
#else
#define SN_LOG log
#endif

/* slack for "t has reached the scheduled instant" with times built from step counts */
static qa_real time_slack(qa_real t)
{
    return QA_R(8.0) * QA_EPS * (QA_R(1.0) + QA_FABS(t));
}

/* ---------------------------------------------------------------- RNG */

static uint64_t splitmix64(uint64_t *x)
{
    uint64_t z = (*x += 0x9E3779B97F4A7C15ULL);
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ULL;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBULL;
    return z ^ (z >> 31);
}

void qa_rng_seed(qa_rng *r, uint64_t seed)
{
    uint64_t x = seed;
    int i;
    if (!r) return;
    for (i = 0; i < 4; i++) r->s[i] = splitmix64(&x);
    r->has_spare = 0;
    r->spare = QA_R(0.0);
}

static uint64_t rotl(uint64_t x, int k)
{
    return (x << k) | (x >> (64 - k));
}

uint64_t qa_rng_next(qa_rng *r)
{
    uint64_t *s = r->s;
    uint64_t result = rotl(s[1] * 5, 7) * 9;
    uint64_t t = s[1] << 17;
    s[2] ^= s[0];
    s[3] ^= s[1];
    s[1] ^= s[2];
    s[0] ^= s[3];
    s[2] ^= t;
    s[3] = rotl(s[3], 45);
    return result;
}

qa_real qa_rng_uniform(qa_rng *r)
{
#if defined(QUADADRC_FLOAT) && QUADADRC_FLOAT
    return (qa_real)(qa_rng_next(r) >> 40) * QA_R(5.9604644775390625e-08); /* 2^-24 */
#else
    return (qa_real)(qa_rng_next(r) >> 11) * QA_R(1.1102230246251565e-16); /* 2^-53 */
#endif
}

qa_real qa_rng_gauss(qa_rng *r)
{
    qa_real u, v, s, f;
    if (r->has_spare) {
        r->has_spare = 0;
        return r->spare;
    }
    do {
        u = QA_R(2.0) * qa_rng_uniform(r) - QA_R(1.0);
        v = QA_R(2.0) * qa_rng_uniform(r) - QA_R(1.0);
        s = u * u + v * v;
    } while (s >= QA_R(1.0) || s == QA_R(0.0));
    f = QA_SQRT(QA_R(-2.0) * SN_LOG(s) / s);
    r->spare = v * f;
    r->has_spare = 1;
    return u * f;
}

/* ---------------------------------------------------------------- motion capture */

void qa_mocap_params_default(qa_mocap_params *p)
{
    if (!p) return;
    p->rate_hz = QA_R(200.0);
    p->latency_s = QA_R(0.005);
    p->jitter_s = 0;
    p->pos_noise_m = QA_R(0.0005);
    p->ang_noise_rad = QA_R(0.0035);
    p->drop_prob = QA_R(0.01);
    p->seed = 1;
}

int qa_mocap_check(const qa_mocap_params *p)
{
    if (!p) return QA_ERR_NULL;
    if (!qa_isfinite(p->rate_hz) || !qa_isfinite(p->latency_s) || !qa_isfinite(p->jitter_s) ||
        !qa_isfinite(p->pos_noise_m) || !qa_isfinite(p->ang_noise_rad) || !qa_isfinite(p->drop_prob))
        return QA_ERR_NONFINITE;
    if (!(p->rate_hz > 0) || p->latency_s < 0 || p->jitter_s < 0 || p->pos_noise_m < 0 || p->ang_noise_rad < 0 ||
        p->drop_prob < 0 || !(p->drop_prob < QA_R(1.0)))
        return QA_ERR_PARAM;
    if ((p->latency_s + p->jitter_s) * p->rate_hz > (qa_real)(QA_MOCAP_RING - 2)) return QA_ERR_CAPACITY;
    return QA_OK;
}

static void frame_none(qa_mocap_frame *f)
{
    int i;
    f->t_capture_s = (qa_real)NAN;
    for (i = 0; i < 3; i++) { f->pos_m[i] = (qa_real)NAN; f->eta_rad[i] = (qa_real)NAN; }
    f->index = -1;
}

int qa_mocap_init(qa_mocap *m, const qa_mocap_params *p)
{
    int st;
    if (!m) return QA_ERR_NULL;
    if ((st = qa_mocap_check(p)) != QA_OK) return st;
    m->p = *p;
    /* stream constant keeps mocap, link and wind streams apart for equal seeds */
    qa_rng_seed(&m->rng, (uint64_t)(unsigned)p->seed ^ 0x6D6F636170000000ULL);
    m->head = 0; m->count = 0; m->next_index = 0;
    m->last_due_s = -(qa_real)INFINITY;
    m->captured = 0; m->dropped = 0; m->delivered = 0; m->overwritten = 0;
    frame_none(&m->last);
    return QA_OK;
}

qa_real qa_mocap_next_capture_s(const qa_mocap *m)
{
    return (qa_real)m->next_index / m->p.rate_hz;
}

int qa_mocap_capture(qa_mocap *m, qa_real t, const qa_real pos_m[3], const qa_real eta_rad[3])
{
    qa_mocap_frame *f;
    qa_real period;
    int i, idx, missed;
    if (!m || !pos_m || !eta_rad) return 0;
    period = QA_R(1.0) / m->p.rate_hz;
    if (t + time_slack(t) < (qa_real)m->next_index * period) return 0;
    idx = m->next_index;
    /* a late call: skip the slots that passed (they were never sampled) */
    missed = (int)((t + time_slack(t)) * m->p.rate_hz) - idx;
    if (missed > 0) idx += missed;
    m->next_index = idx + 1;
    m->captured++;
    /* the drop draw comes first, so the noise sequence does not depend on it */
    if (m->p.drop_prob > 0 && qa_rng_uniform(&m->rng) < m->p.drop_prob) {
        m->dropped++;
        return 1;
    }
    if (m->count == QA_MOCAP_RING) { /* consumer not reading: forget the oldest */
        m->head = (m->head + 1) % QA_MOCAP_RING;
        m->count--;
        m->overwritten++;
    }
    i = (m->head + m->count) % QA_MOCAP_RING;
    f = &m->ring[i];
    m->count++;
    /* delivery: latency + jitter U[0, 1) (drawn only with jitter), order kept */
    m->due_s[i] = t + m->p.latency_s + (m->p.jitter_s > 0 ? m->p.jitter_s * qa_rng_uniform(&m->rng) : QA_R(0.0));
    if (m->due_s[i] < m->last_due_s) m->due_s[i] = m->last_due_s;
    m->last_due_s = m->due_s[i];
    f->t_capture_s = t;
    f->index = idx;
    for (i = 0; i < 3; i++) {
        f->pos_m[i] = pos_m[i] + (m->p.pos_noise_m > 0 ? m->p.pos_noise_m * qa_rng_gauss(&m->rng) : QA_R(0.0));
        f->eta_rad[i] = eta_rad[i] + (m->p.ang_noise_rad > 0 ? m->p.ang_noise_rad * qa_rng_gauss(&m->rng) : QA_R(0.0));
    }
    f->eta_rad[0] = qa_wrap_pi(f->eta_rad[0]);
    return 1;
}

int qa_mocap_read(qa_mocap *m, qa_real t, qa_mocap_frame *out)
{
    int fresh = 0;
    if (!m) return 0;
    while (m->count > 0) {
        const qa_mocap_frame *f = &m->ring[m->head];
        if (m->due_s[m->head] > t + time_slack(t)) break;
        m->last = *f;
        m->head = (m->head + 1) % QA_MOCAP_RING;
        m->count--;
        m->delivered++;
        fresh = 1;
    }
    if (out) *out = m->last;
    return fresh;
}

/* ---------------------------------------------------------------- link */

void qa_link_params_default(qa_link_params *p)
{
    if (!p) return;
    p->latency_s = QA_R(0.012);
    p->jitter_s = QA_R(0.006);
    p->loss_prob = QA_R(0.015);
    p->seed = 2;
}

int qa_link_check(const qa_link_params *p)
{
    if (!p) return QA_ERR_NULL;
    if (!qa_isfinite(p->latency_s) || !qa_isfinite(p->jitter_s) || !qa_isfinite(p->loss_prob))
        return QA_ERR_NONFINITE;
    if (p->latency_s < 0 || p->jitter_s < 0 || p->loss_prob < 0 || !(p->loss_prob < QA_R(1.0)))
        return QA_ERR_PARAM;
    return QA_OK;
}

int qa_link_init(qa_link *l, const qa_link_params *p, const qa_real initial[QA_LINK_WIDTH])
{
    int st, i;
    if (!l) return QA_ERR_NULL;
    if ((st = qa_link_check(p)) != QA_OK) return st;
    l->p = *p;
    qa_rng_seed(&l->rng, (uint64_t)(unsigned)p->seed ^ 0x6C696E6B00000000ULL);
    l->head = 0; l->count = 0;
    l->last_arrival_s = -(qa_real)INFINITY;
    l->held.t_sent_s = (qa_real)NAN;
    l->held.t_arrive_s = (qa_real)NAN;
    l->held.seq = -1;
    for (i = 0; i < QA_LINK_WIDTH; i++) l->held.v[i] = initial ? initial[i] : QA_R(0.0);
    l->sent = 0; l->lost = 0; l->delivered = 0; l->overflowed = 0;
    return QA_OK;
}

int qa_link_send(qa_link *l, qa_real t, const qa_real v[QA_LINK_WIDTH])
{
    qa_link_packet *k;
    qa_real arrive;
    int i, seq;
    if (!l || !v) return 0;
    seq = l->sent++;
    /* both draws every time, so loss does not shift the delay sequence */
    arrive = t + l->p.latency_s + l->p.jitter_s * qa_rng_uniform(&l->rng);
    if (l->p.loss_prob > 0 && qa_rng_uniform(&l->rng) < l->p.loss_prob) {
        l->lost++;
        return 0;
    }
    if (l->count == QA_LINK_QUEUE) {
        l->overflowed++;
        return 0;
    }
    if (arrive < l->last_arrival_s) arrive = l->last_arrival_s; /* FIFO: no overtaking */
    l->last_arrival_s = arrive;
    k = &l->q[(l->head + l->count) % QA_LINK_QUEUE];
    l->count++;
    k->t_sent_s = t;
    k->t_arrive_s = arrive;
    k->seq = seq;
    for (i = 0; i < QA_LINK_WIDTH; i++) k->v[i] = v[i];
    return 1;
}

int qa_link_poll(qa_link *l, qa_real t, qa_link_packet *out)
{
    int n = 0;
    if (!l) return 0;
    while (l->count > 0 && l->q[l->head].t_arrive_s <= t + time_slack(t)) {
        l->held = l->q[l->head];
        l->head = (l->head + 1) % QA_LINK_QUEUE;
        l->count--;
        l->delivered++;
        n++;
    }
    if (out) *out = l->held;
    return n;
}
