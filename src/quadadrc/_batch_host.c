/* Host binding only: the data-parallel batch of core/src/sim_batch.c compiled twice more on
 * x86-64, for AVX2 (here) and for AVX-512 (_batch_avx512.c); the widest build the CPU runs
 * is chosen at run time (the core itself stays C99 and builds for the baseline of the
 * target: SSE2 on x86-64). Every build runs the same IEEE operations lane by lane (no fused
 * multiply-add: -std=c99 keeps -ffp-contract=off), so their summaries are identical; only
 * the vector width differs. GCC's target pragma and __builtin_cpu_supports are
 * extensions, hence outside core/. */
#if defined(__x86_64__) && defined(__GNUC__) && !defined(__clang__)
#define QA_HOST_X86 1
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
int qa_sim_run_batch_simd_avx512(const qa_sim_config *c, int n, qa_sim_summary *summaries); /* _batch_avx512.c */
int qa_sim_run_batch_simd(const qa_sim_config *c, int n, qa_sim_summary *summaries);
#else
#define QA_HOST_X86 0
#include "quadadrc/sim.h"
#endif

/* the widest build this CPU runs: 2 AVX-512, 1 AVX2, 0 the baseline */
int qa_host_simd_level(void)
{
#if QA_HOST_X86
    if (__builtin_cpu_supports("avx512f") && __builtin_cpu_supports("avx512dq") && __builtin_cpu_supports("avx512vl"))
        return 2;
    if (__builtin_cpu_supports("avx2")) return 1;
#endif
    return 0;
}

/* 1 when the CPU runs the AVX2 build (an x86-64 CPU with AVX2), else 0 */
int qa_host_simd_avx2(void)
{
    return qa_host_simd_level() >= 1;
}

/* qa_sim_run_batch_simd built for vector level min(level, qa_host_simd_level()) */
int qa_host_sim_batch_level(const qa_sim_config *c, int n, qa_sim_summary *summaries, int level)
{
    int top = qa_host_simd_level();
    if (level > top) level = top;
#if QA_HOST_X86
    if (level >= 2) return qa_sim_run_batch_simd_avx512(c, n, summaries);
    if (level == 1) return qa_sim_run_batch_simd_avx2(c, n, summaries);
#endif
    return qa_sim_run_batch_simd(c, n, summaries);
}

/* qa_sim_run_batch_simd at the widest vector build this CPU runs */
int qa_host_sim_batch(const qa_sim_config *c, int n, qa_sim_summary *summaries)
{
    return qa_host_sim_batch_level(c, n, summaries, 2);
}
