/* Host binding only: the data-parallel batch of core/src/sim_batch.c compiled a second time
 * for AVX2 on x86-64, chosen at run time from the CPU (the core itself stays C99 and builds
 * for the baseline of the target: SSE2 on x86-64). Both builds run the same IEEE operations
 * lane by lane (no fused multiply-add: -std=c99 keeps -ffp-contract=off), so their
 * summaries are identical; only the vector width differs. GCC's target pragma and
 * __builtin_cpu_supports are extensions, hence outside core/. */
#if defined(__x86_64__) && defined(__GNUC__) && !defined(__clang__)
#define QA_HOST_AVX2 1
#pragma GCC push_options
#pragma GCC target("avx2")
#define qa_sim_run_batch_simd qa_sim_run_batch_simd_avx2
#define qa_sim_simd_eligible qa_sim_simd_eligible_avx2
#define qa_sim_vsincos qa_sim_vsincos_avx2
#define qa_sim_vatan qa_sim_vatan_avx2
#include "../../core/src/sim_batch.c"
#undef qa_sim_run_batch_simd
#undef qa_sim_simd_eligible
#undef qa_sim_vsincos
#undef qa_sim_vatan
#pragma GCC pop_options
int qa_sim_run_batch_simd(const qa_sim_config *c, int n, qa_sim_summary *summaries);
#else
#define QA_HOST_AVX2 0
#include "quadadrc/sim.h"
#endif

/* 1 when qa_host_sim_batch runs the AVX2 build (an x86-64 CPU with AVX2), else 0 */
int qa_host_simd_avx2(void)
{
#if QA_HOST_AVX2
    return __builtin_cpu_supports("avx2") ? 1 : 0;
#else
    return 0;
#endif
}

/* qa_sim_run_batch_simd at the widest vector build this CPU runs */
int qa_host_sim_batch(const qa_sim_config *c, int n, qa_sim_summary *summaries)
{
#if QA_HOST_AVX2
    if (qa_host_simd_avx2()) return qa_sim_run_batch_simd_avx2(c, n, summaries);
#endif
    return qa_sim_run_batch_simd(c, n, summaries);
}
