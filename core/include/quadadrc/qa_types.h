/* quadadrc core: scalar type, status codes and math wrappers shared by every module.
 *
 * Build with -DQUADADRC_FLOAT=1 to make every real a float (Cortex-M4F, single
 * precision FPU); the default is double. No heap, no globals, no I/O anywhere in core/.
 */
#ifndef QUADADRC_QA_TYPES_H
#define QUADADRC_QA_TYPES_H

/* QUADADRC_CDEF: set by the Python build when it preprocesses the headers into a cffi
 * cdef; it sees only the declarations (double precision), no system headers. */
#ifdef QUADADRC_CDEF
typedef double qa_real;
#else
#include <math.h>

#if defined(QUADADRC_FLOAT) && QUADADRC_FLOAT
typedef float qa_real;
#define QA_R(x) ((qa_real)(x##f))
#define QA_SQRT sqrtf
#define QA_SIN sinf
#define QA_COS cosf
#define QA_TAN tanf
#define QA_ATAN atanf
#define QA_ATAN2 atan2f
#define QA_ASIN asinf
#define QA_FABS fabsf
#define QA_FMOD fmodf
#define QA_POW powf
#define QA_EXP expf
#define QA_CBRT cbrtf
#define QA_EPS 1.1920929e-07f
#else
typedef double qa_real;
#define QA_R(x) ((qa_real)(x))
#define QA_SQRT sqrt
#define QA_SIN sin
#define QA_COS cos
#define QA_TAN tan
#define QA_ATAN atan
#define QA_ATAN2 atan2
#define QA_ASIN asin
#define QA_FABS fabs
#define QA_FMOD fmod
#define QA_POW pow
#define QA_EXP exp
#define QA_CBRT cbrt
#define QA_EPS 2.220446049250313e-16
#endif
#endif /* QUADADRC_CDEF */

#ifndef QUADADRC_CDEF
#define QA_G QA_R(9.81)
#define QA_PI QA_R(3.14159265358979323846)
#endif

/* Status codes returned by every fallible core function (0 = success). The Python
 * binding maps each to an exception whose message comes from qa_status_message(). */
typedef enum {
    QA_OK = 0,
    QA_ERR_NULL = 1,          /* a required pointer argument is NULL */
    QA_ERR_ORDER = 2,         /* observer order r outside 1..3 */
    QA_ERR_NONFINITE = 3,     /* a parameter is NaN or infinite */
    QA_ERR_NOT_HURWITZ = 4,   /* gains give a non-Hurwitz error polynomial */
    QA_ERR_DT = 5,            /* time step not positive, or plant dt > controller Ts */
    QA_ERR_METHOD = 6,        /* unknown discretization / integrator / kind */
    QA_ERR_PARAM = 7,         /* a parameter is out of its allowed range */
    QA_ERR_CAPACITY = 8,      /* caller-provided buffer too small */
    QA_ERR_UNSTABLE = 9,      /* discretized observer not stable at this dt */
    QA_ERR_DIVERGED = 10      /* the simulated state became non-finite or absurd */
} qa_status;

const char *qa_status_message(int status);

#ifndef QUADADRC_CDEF
/* Small helpers used on every step: inline so the hot loops pay no call. */
static inline int qa_isfinite(qa_real v)
{
    /* v − v is 0 for finite v and NaN for ±inf and NaN */
    return (v - v) == (v - v);
}
static inline int qa_all_finite(const qa_real *v, int n)
{
    int i;
    for (i = 0; i < n; i++)
        if (!qa_isfinite(v[i])) return 0;
    return 1;
}
static inline qa_real qa_clamp(qa_real v, qa_real lo, qa_real hi)
{
    return (v < lo) ? lo : ((v > hi) ? hi : v);
}
static inline qa_real qa_sign(qa_real v)
{
    return (v > 0) ? QA_R(1.0) : ((v < 0) ? QA_R(-1.0) : QA_R(0.0));
}
/* PT1 low-pass update s += g (x − s), g the filter gain; returns the new s */
static inline qa_real qa_pt1(qa_real *s, qa_real g, qa_real x)
{
    *s += g * (x - *s);
    return *s;
}
/* piecewise-linear y(x) of a table with strictly increasing xs, for xs[0] < x < xs[n-1]
 * (the callers handle the ends) */
static inline qa_real qa_interp_table(const qa_real *xs, const qa_real *ys, int n, qa_real x)
{
    int i;
    for (i = 1; i < n - 1 && x > xs[i]; i++) { }
    return ys[i - 1] + (ys[i] - ys[i - 1]) * (x - xs[i - 1]) / (xs[i] - xs[i - 1]);
}
#endif
/* Helpers defined in qa_util.c. */
/* n = round(a / b) when a is an integer multiple of b (to 1e-6 relative) and b > 0;
 * -1 when it is not (or a value is non-finite); QA_MULTIPLE_TOO_MANY when a / b is beyond
 * what a 32-bit long holds (no overflowing cast). Used for step counts. */
#define QA_MULTIPLE_TOO_MANY 2100000000
long qa_multiple_of(qa_real a, qa_real b);
/* ⌈a⌋^p = |a|^p sign(a) (EQUATIONS.md notation) */
qa_real qa_spow(qa_real a, qa_real p);
/* wrap an angle to (-pi, pi] */
qa_real qa_wrap_pi(qa_real a);

#endif
