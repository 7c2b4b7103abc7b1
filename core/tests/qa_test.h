/* Minimal test harness for the C unit tests: CHECK and CHECK_NEAR count failures,
 * TEST_MAIN_END prints the tally and sets the exit status. */
#ifndef QA_TEST_H
#define QA_TEST_H
#include <stdio.h>
#include <math.h>

static int qa_test_failures = 0;
static int qa_test_checks = 0;

#define CHECK(cond) do { qa_test_checks++; if (!(cond)) { qa_test_failures++; \
    fprintf(stderr, "%s:%d: CHECK failed: %s\n", __FILE__, __LINE__, #cond); } } while (0)

#define CHECK_NEAR(a, b, tol) do { double qa_a_ = (double)(a), qa_b_ = (double)(b); \
    qa_test_checks++; if (!(fabs(qa_a_ - qa_b_) <= (double)(tol))) { qa_test_failures++; \
    fprintf(stderr, "%s:%d: CHECK_NEAR failed: %s = %.17g, %s = %.17g, tol %g\n", \
            __FILE__, __LINE__, #a, qa_a_, #b, qa_b_, (double)(tol)); } } while (0)

#define TEST_MAIN_END() do { printf("%d checks, %d failures\n", qa_test_checks, qa_test_failures); \
    return qa_test_failures ? 1 : 0; } while (0)
#endif
