/* Host binding only: core/src/sim_batch.c built for AVX-512 (F, DQ, VL, 512-bit vectors
 * preferred: a block of 16 lanes is two vectors per operation), run by _batch_host.c on a
 * CPU that has it. The same IEEE operations as the baseline build (no fused multiply-add),
 * hence the same summaries bit for bit. */
#if defined(__x86_64__) && defined(__GNUC__) && !defined(__clang__)
#pragma GCC target("avx512f,avx512dq,avx512vl,prefer-vector-width=512")
#define qa_sim_run_batch_simd qa_sim_run_batch_simd_avx512
#define qa_sim_simd_eligible qa_sim_simd_eligible_avx512
#define qa_sim_vsincos qa_sim_vsincos_avx512
#define qa_sim_vatan qa_sim_vatan_avx512
#include "../../core/src/sim_batch.c"
#else
typedef int qa_batch_avx512_unused; /* ISO C: a translation unit is not empty */
#endif
