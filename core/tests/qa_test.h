/* Minimal test harness for the C unit tests: CHECK and CHECK_NEAR count failures,
 * TEST_MAIN_END prints the tally and sets the exit status.
 *
 * The same tests run in double (host) and in single precision (-DQUADADRC_FLOAT=1, on the
 * host and on the Cortex-M4F). A tolerance written for double is the test's physical or
 * numerical claim; in single precision no result can be closer to its exact value than
 * its rounding allows. A result obtained through n roundings, each within u = ε/2 of
 * the exact value (ε = QA_EPS, the machine epsilon of qa_real), is within n·u relative
 * of it (to first order). CHECK_NEAR therefore accepts
 *     |a − b| ≤ max(tol, QA_TEST_OPS · u · max(1, |b|))
 * with QA_TEST_OPS = 32 roundings for a closed-form expression of the core (a few
 * trigonometric functions, a quotient, a sum of products); CHECK_NEAR_N states n for a
 * result integrated over n steps (each step rounds the state once or a few times, so
 * n steps of a k-rounding update give n·k). In double the rounding term is below every
 * tolerance the tests use (32 · 1.1e-16 ≈ 3.6e-15 relative), and the double checks are
 * kept exactly as written: the term is applied in single precision only. */
#ifndef QA_TEST_H
#define QA_TEST_H
#include <stdio.h>
#include <math.h>
#include "quadadrc/qa_types.h"

static int qa_test_failures = 0;
static int qa_test_checks = 0;

#define CHECK(cond) do { qa_test_checks++; if (!(cond)) { qa_test_failures++; \
    fprintf(stderr, "%s:%d: CHECK failed: %s\n", __FILE__, __LINE__, #cond); } } while (0)

#if defined(QUADADRC_FLOAT) && QUADADRC_FLOAT
#define QA_TEST_SINGLE 1
#else
#define QA_TEST_SINGLE 0
#endif
#define QA_TEST_U (0.5 * (double)QA_EPS)      /* unit roundoff of qa_real */
#define QA_TEST_OPS 32.0

/* tolerance of a result of n roundings with magnitude scale (see the header comment) */
static inline double qa_test_tol(double tol, double n, double scale)
{
    double round = QA_TEST_SINGLE ? n * QA_TEST_U * (fabs(scale) > 1.0 ? fabs(scale) : 1.0) : 0.0;
    return round > tol ? round : tol;
}

#define CHECK_NEAR_N(a, b, tol, n) do { double qa_a_ = (double)(a), qa_b_ = (double)(b); \
    double qa_t_ = qa_test_tol((double)(tol), (double)(n), qa_b_); \
    qa_test_checks++; if (!(fabs(qa_a_ - qa_b_) <= qa_t_)) { qa_test_failures++; \
    fprintf(stderr, "%s:%d: CHECK_NEAR failed: %s = %.17g, %s = %.17g, tol %g\n", \
            __FILE__, __LINE__, #a, qa_a_, #b, qa_b_, qa_t_); } } while (0)
#define CHECK_NEAR(a, b, tol) CHECK_NEAR_N(a, b, tol, QA_TEST_OPS)

#define TEST_MAIN_END() do { printf("%d checks, %d failures\n", qa_test_checks, qa_test_failures); \
    return qa_test_failures ? 1 : 0; } while (0)
#endif
