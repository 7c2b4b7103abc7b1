/* Reference trajectories with analytic derivatives: hold, Lissajous, circle, the smooth
 * polynomial segment of EQUATIONS.md §8, and piecewise sequences of them. */
#ifndef QUADADRC_REFERENCE_H
#define QUADADRC_REFERENCE_H
#include "quadadrc/qa_types.h"

#define QA_REF_MAX_SEGMENTS 8

typedef enum {
    QA_REF_HOLD = 0,       /* p = p0 */
    QA_REF_LISSAJOUS = 1,  /* p_i = offset_i + amp_i sin(freq_i τ + phase_i) */
    QA_REF_CIRCLE = 2,     /* x = cx + r cos(ω τ + φ0), y = cy + r sin(ω τ + φ0), z = cz */
    QA_REF_POLY = 3,       /* p = p0 + (p1 − p0) β(τ / duration), β of §8 */
    QA_REF_SPIRAL = 4      /* the circle with radius ρ = radius0 + (radius − radius0) β(τ / duration):
                            * onto a circle from its centre (radius0 = 0) or off it, all four
                            * derivatives continuous; a circle of radius `radius` after duration */
} qa_ref_kind;

/* One primitive; τ = t − t_begin is the segment's local time. Yaw, for every kind:
 * ψ* = yaw0 + yaw_rate τ + yaw_amp sin(yaw_freq τ + yaw_phase). */
typedef struct {
    int kind;
    qa_real t_begin;                 /* s, start of the segment in a sequence */
    qa_real p0[3], p1[3];            /* hold point / poly start and end / circle centre = p0 */
    qa_real amp[3], freq[3], phase[3], offset[3]; /* Lissajous */
    qa_real radius, omega, phase0;   /* circle, spiral (its end radius) */
    qa_real radius0;                 /* spiral: start radius */
    qa_real duration;                /* poly, spiral, s */
    qa_real yaw0, yaw_rate, yaw_amp, yaw_freq, yaw_phase;
} qa_ref_segment;

/* Segments sorted by t_begin; segment i is active on [t_begin_i, t_begin_{i+1}); the
 * first is active before its t_begin too. */
typedef struct {
    int count;
    qa_ref_segment seg[QA_REF_MAX_SEGMENTS];
} qa_reference;

typedef struct {
    qa_real pos[3], vel[3], acc[3], jerk[3], snap[3];
    qa_real yaw, yaw_rate, yaw_acc;
} qa_ref_sample;

int qa_reference_check(const qa_reference *r);
/* β(s) = s⁵(252 − 1050 s + 1800 s² − 1575 s³ + 700 s⁴ − 126 s⁵) and its derivatives
 * d^k β / ds^k for k = 0..4, s clipped to [0, 1]. */
void qa_smooth_step(qa_real s, qa_real d[5]);
void qa_reference_eval(const qa_reference *r, qa_real t, qa_ref_sample *out);

#endif
