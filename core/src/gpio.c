/* GPIO observer: gains (eq. 10), discretization (Euler / RK4 / ZOH) and the step. */
#include "quadadrc/gpio.h"

#define QA_AUG_MAX (QA_GPIO_MAX_N + 2) /* augmented [A B L; 0 0 0] for the discretization */
#define QA_STATE_LIMIT QA_R(1e15)

/* coefficients c[0..deg] of prod (s + roots) built incrementally: c <- c * (s + a) */
static void poly_mul_linear(qa_real *c, int deg, qa_real a)
{
    int i;
    c[deg + 1] = c[deg];
    for (i = deg; i > 0; i--) c[i] = c[i - 1] + a * c[i];
    c[0] = a * c[0];
}

static int check_order(int r)
{
    return (r >= 1 && r <= QA_GPIO_MAX_R) ? QA_OK : QA_ERR_ORDER;
}

int qa_gpio_gains_hurwitz(int r, qa_real zeta, qa_real wn, qa_real p, qa_real lambda_out[])
{
    qa_real c[QA_GPIO_MAX_N + 1];
    int i, deg;
    if (!lambda_out) return QA_ERR_NULL;
    if (check_order(r) != QA_OK) return QA_ERR_ORDER;
    if (!qa_isfinite(zeta) || !qa_isfinite(wn) || !qa_isfinite(p)) return QA_ERR_NONFINITE;
    if (zeta <= 0 || wn <= 0) return QA_ERR_NOT_HURWITZ;
    if (p <= 0) p = wn; /* the paper names only ζ and ωn: p = ωn by default */
    /* s² + 2ζωn s + ωn² */
    c[0] = wn * wn; c[1] = QA_R(2.0) * zeta * wn; c[2] = QA_R(1.0);
    deg = 2;
    for (i = 0; i < r; i++) { poly_mul_linear(c, deg, p); deg++; }
    for (i = 0; i < deg; i++) lambda_out[i] = c[i];
    for (i = deg; i < QA_GPIO_MAX_N; i++) lambda_out[i] = 0;
    return QA_OK;
}

int qa_gpio_gains_bandwidth(int r, qa_real wo, qa_real lambda_out[])
{
    qa_real c[QA_GPIO_MAX_N + 1];
    int i, deg;
    if (!lambda_out) return QA_ERR_NULL;
    if (check_order(r) != QA_OK) return QA_ERR_ORDER;
    if (!qa_isfinite(wo)) return QA_ERR_NONFINITE;
    if (wo <= 0) return QA_ERR_NOT_HURWITZ;
    c[0] = QA_R(1.0);
    deg = 0;
    for (i = 0; i < r + 2; i++) { poly_mul_linear(c, deg, wo); deg++; }
    for (i = 0; i < deg; i++) lambda_out[i] = c[i];
    for (i = deg; i < QA_GPIO_MAX_N; i++) lambda_out[i] = 0;
    return QA_OK;
}

int qa_poly_is_hurwitz(int n, const qa_real lambda[])
{
    /* Routh array of s^n + lambda[n-1] s^(n-1) + ... + lambda[0]; Hurwitz iff the first
     * column stays strictly positive. */
    qa_real row[2][QA_GPIO_MAX_N + 1];
    qa_real a[QA_GPIO_MAX_N + 1];
    int i, k, len0, len1;
    if (!lambda) return QA_ERR_NULL;
    if (n < 1 || n > QA_GPIO_MAX_N) return QA_ERR_ORDER;
    for (i = 0; i < n; i++) {
        if (!qa_isfinite(lambda[i])) return QA_ERR_NONFINITE;
        if (lambda[i] <= 0) return QA_ERR_NOT_HURWITZ; /* necessary condition */
    }
    /* a[0] = leading coefficient ... a[n] = constant term */
    a[0] = QA_R(1.0);
    for (i = 1; i <= n; i++) a[i] = lambda[n - i];
    len0 = 0; len1 = 0;
    for (i = 0; i <= n; i += 2) row[0][len0++] = a[i];
    for (i = 1; i <= n; i += 2) row[1][len1++] = a[i];
    for (k = 0; k < n - 1; k++) {
        qa_real next[QA_GPIO_MAX_N + 1];
        int lenn = len0 - 1;
        if (row[1][0] <= 0) return QA_ERR_NOT_HURWITZ;
        for (i = 0; i < lenn; i++) {
            qa_real b = (i + 1 < len1) ? row[1][i + 1] : QA_R(0.0);
            next[i] = (row[1][0] * row[0][i + 1] - row[0][0] * b) / row[1][0];
        }
        for (i = 0; i < len1; i++) row[0][i] = row[1][i];
        len0 = len1;
        for (i = 0; i < lenn; i++) row[1][i] = next[i];
        len1 = lenn;
        if (len1 <= 0) break;
    }
    if (len1 > 0 && row[1][0] <= 0) return QA_ERR_NOT_HURWITZ;
    return QA_OK;
}

int qa_poly_is_schur(int n, const qa_real a_in[])
{
    /* Schur–Cohn recursion: p_{k-1}(z) = (p_k(z) − γ z^k p_k(1/z)) / z, γ = a0/ak;
     * all roots inside the unit circle iff |γ| < 1 at every stage. */
    qa_real a[QA_GPIO_MAX_N + 2] = {0};
    int i, k;
    if (!a_in) return QA_ERR_NULL;
    if (n < 1 || n > QA_GPIO_MAX_N + 1) return QA_ERR_ORDER;
    for (i = 0; i <= n; i++) {
        if (!qa_isfinite(a_in[i])) return QA_ERR_NONFINITE;
        a[i] = a_in[i];
    }
    if (a[n] == 0) return QA_ERR_PARAM;
    for (k = n; k >= 1; k--) {
        qa_real gamma = a[0] / a[k];
        qa_real b[QA_GPIO_MAX_N + 2];
        if (!(QA_FABS(gamma) < QA_R(1.0))) return QA_ERR_UNSTABLE;
        for (i = 0; i < k; i++) b[i] = a[i + 1] - gamma * a[k - 1 - i];
        for (i = 0; i < k; i++) a[i] = b[i];
    }
    return QA_OK;
}

/* m-by-m matrix product c = a b (row-major, m <= QA_AUG_MAX) */
static void mat_mul(int m, const qa_real *a, const qa_real *b, qa_real *c)
{
    int i, j, k;
    for (i = 0; i < m; i++)
        for (j = 0; j < m; j++) {
            qa_real s = 0;
            for (k = 0; k < m; k++) s += a[i * m + k] * b[k * m + j];
            c[i * m + j] = s;
        }
}

/* Taylor sum  sum_{k=0}^{order} M^k / k!  with scaling and squaring when squarings > 0. */
static void mat_taylor(int m, const qa_real *mat, int order, int squarings, qa_real *out)
{
    qa_real term[QA_AUG_MAX * QA_AUG_MAX], tmp[QA_AUG_MAX * QA_AUG_MAX];
    qa_real scaled[QA_AUG_MAX * QA_AUG_MAX];
    qa_real scale = QA_R(1.0);
    int i, k;
    for (i = 0; i < squarings; i++) scale *= QA_R(0.5);
    for (i = 0; i < m * m; i++) scaled[i] = mat[i] * scale;
    for (i = 0; i < m * m; i++) { out[i] = 0; term[i] = 0; }
    for (i = 0; i < m; i++) { out[i * m + i] = QA_R(1.0); term[i * m + i] = QA_R(1.0); }
    for (k = 1; k <= order; k++) {
        mat_mul(m, term, scaled, tmp);
        for (i = 0; i < m * m; i++) { term[i] = tmp[i] / (qa_real)k; out[i] += term[i]; }
    }
    for (k = 0; k < squarings; k++) {
        mat_mul(m, out, out, tmp);
        for (i = 0; i < m * m; i++) out[i] = tmp[i];
    }
}

/* e^M by scaling and squaring: halve until the ∞-norm is below 1/4, Taylor of order 14. */
static void mat_expm(int m, const qa_real *mat, qa_real *out)
{
    qa_real norm = 0;
    int i, j, sq = 0;
    for (i = 0; i < m; i++) {
        qa_real rs = 0;
        for (j = 0; j < m; j++) rs += QA_FABS(mat[i * m + j]);
        if (rs > norm) norm = rs;
    }
    while (norm > QA_R(0.25) && sq < 60) { norm *= QA_R(0.5); sq++; }
    mat_taylor(m, mat, 14, sq, out);
}

/* Solve a x = b in place (n <= QA_GPIO_MAX_N) by Gaussian elimination with partial pivoting. */
static int solve(int n, qa_real *a, qa_real *b)
{
    int i, j, k;
    for (k = 0; k < n; k++) {
        int piv = k;
        for (i = k + 1; i < n; i++) if (QA_FABS(a[i * n + k]) > QA_FABS(a[piv * n + k])) piv = i;
        if (a[piv * n + k] == 0) return QA_ERR_PARAM;
        if (piv != k) {
            qa_real t;
            for (j = 0; j < n; j++) { t = a[k * n + j]; a[k * n + j] = a[piv * n + j]; a[piv * n + j] = t; }
            t = b[k]; b[k] = b[piv]; b[piv] = t;
        }
        for (i = k + 1; i < n; i++) {
            qa_real f = a[i * n + k] / a[k * n + k];
            for (j = k; j < n; j++) a[i * n + j] -= f * a[k * n + j];
            b[i] -= f * b[k];
        }
    }
    for (i = n - 1; i >= 0; i--) {
        qa_real acc = b[i];
        for (j = i + 1; j < n; j++) acc -= a[i * n + j] * b[j];
        b[i] = acc / a[i * n + i];
    }
    return QA_OK;
}

/* The integrator chain exactly sampled: Φ = e^(A0 dt), (A0 dt)^k / k! on the k-th
 * superdiagonal (A0 is nilpotent), into phi with row stride `stride`; u enters x2, so
 * Γ_i = dt^(2−i)/(2−i)! for i <= 1: Γ0 = dt²/2, Γ1 = dt, the others 0. */
static void chain_sampled(int n, qa_real dt, qa_real *phi, int stride, qa_real *gam)
{
    int i, k;
    qa_real fact;
    for (i = 0; i < n; i++)
        for (k = 0; k < n; k++) phi[i * stride + k] = 0;
    for (i = 0; i < n; i++) {
        fact = QA_R(1.0);
        for (k = 0; i + k < n; k++) {
            if (k > 0) fact *= dt / (qa_real)k;
            phi[i * stride + i + k] = fact;
        }
    }
    for (i = 0; i < n; i++) gam[i] = 0;
    gam[0] = dt * dt / QA_R(2.0);
    gam[1] = dt;
}

/* QA_DISC_SAMPLED: x̂[k+1] = Φ x̂ + Γ u + Ld (y − x̂1) with Φ = e^(A0 dt), Γ = ∫ e^(A0 s) B ds
 * of the integrator chain (exact: A0 is nilpotent), and Ld by Ackermann so that
 * det(zI − (Φ − Ld C)) = Π (z − e^(s_i dt)), the s_i being the roots of the designed
 * continuous polynomial. The exact map of those roots is the ZOH of the continuous error
 * dynamics, whose characteristic polynomial we already obtain from the matrix exponential
 * of the companion matrix. Writes the augmented [Ad Bd Ld] into phi (stride m). */
static int sampled_design(int n, const qa_real lambda[], qa_real dt, qa_real *phi, int m)
{
    qa_real comp[QA_AUG_MAX * QA_AUG_MAX], ecomp[QA_AUG_MAX * QA_AUG_MAX];
    qa_real fi[QA_GPIO_MAX_N * QA_GPIO_MAX_N], pw[QA_GPIO_MAX_N * QA_GPIO_MAX_N], tmp[QA_GPIO_MAX_N * QA_GPIO_MAX_N];
    qa_real pphi[QA_GPIO_MAX_N * QA_GPIO_MAX_N], obs[QA_GPIO_MAX_N * QA_GPIO_MAX_N], rhs[QA_GPIO_MAX_N];
    qa_real cp[QA_GPIO_MAX_N + 1], gam[QA_GPIO_MAX_N];
    qa_gpio probe;
    int i, j, k, st;
    /* desired discrete polynomial: characteristic polynomial of e^(C_λ dt), C_λ the companion
     * matrix of the continuous error polynomial (its eigenvalues are e^(s_i dt)) */
    for (i = 0; i < n * n; i++) comp[i] = 0;
    for (i = 0; i < n - 1; i++) comp[i * n + i + 1] = dt;
    for (j = 0; j < n; j++) comp[(n - 1) * n + j] = -lambda[j] * dt;
    mat_expm(n, comp, ecomp);
    probe.n = n;
    for (i = 0; i < n; i++)
        for (j = 0; j < n; j++) probe.ad[i * QA_GPIO_MAX_N + j] = ecomp[i * n + j];
    if ((st = qa_gpio_error_charpoly(&probe, cp)) != QA_OK) return st;
    chain_sampled(n, dt, fi, n, gam);
    /* one pass over the powers Φ^k: p(Φ) = Σ cp_k Φ^k, and the observability matrix
     * rows C Φ^k (C = e1ᵀ): row k = first row of Φ^k */
    for (i = 0; i < n * n; i++) { pphi[i] = 0; pw[i] = 0; }
    for (i = 0; i < n; i++) pw[i * n + i] = QA_R(1.0);
    for (k = 0; k <= n; k++) {
        if (k < n)
            for (j = 0; j < n; j++) obs[k * n + j] = pw[j];
        for (i = 0; i < n * n; i++) pphi[i] += cp[k] * pw[i];
        mat_mul(n, pw, fi, tmp);
        for (i = 0; i < n * n; i++) pw[i] = tmp[i];
    }
    /* Ackermann: Ld = p(Φ) O⁻¹ e_n; solve O w = e_n, then Ld = p(Φ) w */
    for (i = 0; i < n; i++) rhs[i] = (i == n - 1) ? QA_R(1.0) : QA_R(0.0);
    if ((st = solve(n, obs, rhs)) != QA_OK) return st;
    for (i = 0; i < m * m; i++) phi[i] = 0;
    for (i = 0; i < n; i++) {
        qa_real l = 0;
        for (j = 0; j < n; j++) l += pphi[i * n + j] * rhs[j];
        for (j = 0; j < n; j++) phi[i * m + j] = fi[i * n + j];
        phi[i * m + 0] -= l;             /* Φ − Ld C */
        phi[i * m + n] = gam[i];         /* Γ */
        phi[i * m + n + 1] = l;          /* Ld */
    }
    return QA_OK;
}

int qa_gpio_init(qa_gpio *o, int r, const qa_real lambda[], qa_real dt, int method)
{
    qa_real aug[QA_AUG_MAX * QA_AUG_MAX], phi[QA_AUG_MAX * QA_AUG_MAX];
    qa_real cp[QA_GPIO_MAX_N + 1];
    int n, m, i, j, st;
    if (!o || !lambda) return QA_ERR_NULL;
    if (check_order(r) != QA_OK) return QA_ERR_ORDER;
    n = 2 + r;
    if (!qa_isfinite(dt)) return QA_ERR_NONFINITE;
    if (dt <= 0) return QA_ERR_DT;
    if (method != QA_DISC_EULER && method != QA_DISC_RK4 && method != QA_DISC_ZOH && method != QA_DISC_SAMPLED)
        return QA_ERR_METHOD;
    st = qa_poly_is_hurwitz(n, lambda);
    if (st != QA_OK) return st;

    /* continuous observer, augmented with the held inputs u and y:
     * d/dt [x; u; y] = [[A − L C, B, L]; 0] [x; u; y] with L = (λ(n−1), …, λ0) */
    m = n + 2;
    for (i = 0; i < m * m; i++) aug[i] = 0;
    for (i = 0; i < n - 1; i++) aug[i * m + (i + 1)] = dt;          /* chain of integrators */
    for (i = 0; i < n; i++) {
        qa_real li = lambda[n - 1 - i];
        aug[i * m + 0] -= li * dt;                                  /* − L C */
        aug[i * m + (n + 1)] = li * dt;                             /* + L y */
    }
    aug[1 * m + n] = dt;                                            /* + B u (enters x2) */

    if (method == QA_DISC_SAMPLED) {
        st = sampled_design(n, lambda, dt, phi, m);
        if (st != QA_OK) return st;
    } else if (method == QA_DISC_EULER) {
        mat_taylor(m, aug, 1, 0, phi);
    } else if (method == QA_DISC_RK4) {
        /* RK4 on a linear system with held inputs is exactly its 4th-order Taylor map */
        mat_taylor(m, aug, 4, 0, phi);
    } else {
        mat_expm(m, aug, phi);
    }

    o->r = r; o->n = n; o->method = method; o->dt = dt;
    for (i = 0; i < QA_GPIO_MAX_N; i++) {
        o->lambda[i] = (i < n) ? lambda[i] : QA_R(0.0);
        o->bd[i] = 0; o->ld[i] = 0; o->md[i] = 0; o->x[i] = 0;
        for (j = 0; j < QA_GPIO_MAX_N; j++) o->ad[i * QA_GPIO_MAX_N + j] = 0;
    }
    for (i = 0; i < n; i++) {
        for (j = 0; j < n; j++) {
            if (!qa_isfinite(phi[i * m + j])) return QA_ERR_NONFINITE;
            o->ad[i * QA_GPIO_MAX_N + j] = phi[i * m + j];
        }
        o->bd[i] = phi[i * m + n];
        o->ld[i] = phi[i * m + n + 1];
    }
    st = qa_gpio_error_charpoly(o, cp);
    if (st != QA_OK) return st;
    if (qa_poly_is_schur(n, cp) != QA_OK) return QA_ERR_UNSTABLE;
    /* current-estimator gain md: Φm md = ld, Φm = ad + ld e1ᵀ */
    for (i = 0; i < n; i++) {
        for (j = 0; j < n; j++) aug[i * n + j] = o->ad[i * QA_GPIO_MAX_N + j];
        aug[i * n + 0] += o->ld[i];
        o->md[i] = o->ld[i];
    }
    if (solve(n, aug, o->md) != QA_OK) return QA_ERR_UNSTABLE;
    for (i = 0; i < n; i++) if (!qa_isfinite(o->md[i])) return QA_ERR_NONFINITE;
    return QA_OK;
}

int qa_gpio_hold_bias(const qa_gpio *o, qa_real *bias_per_speed)
{
    qa_real a[QA_GPIO_MAX_N * QA_GPIO_MAX_N], rhs[QA_GPIO_MAX_N];
    int i, j, n;
    if (!o || !bias_per_speed) return QA_ERR_NULL;
    n = o->n;
    if (n < 3 || n > QA_GPIO_MAX_N) return QA_ERR_ORDER;
    for (i = 0; i < n; i++) {
        for (j = 0; j < n; j++) a[i * n + j] = (i == j ? QA_R(1.0) : QA_R(0.0)) - o->ad[i * QA_GPIO_MAX_N + j];
        /* ad x0 + ld dt − x1: x0 = e2 (unit speed), x1 = dt e1 + e2 */
        rhs[i] = o->ad[i * QA_GPIO_MAX_N + 1] + o->ld[i] * o->dt - (i == 0 ? o->dt : i == 1 ? QA_R(1.0) : QA_R(0.0));
    }
    if (solve(n, a, rhs) != QA_OK) return QA_ERR_UNSTABLE;
    *bias_per_speed = rhs[2];
    return qa_isfinite(rhs[2]) ? QA_OK : QA_ERR_NONFINITE;
}

void qa_gpio_current(const qa_gpio *o, qa_real y, qa_real xc[])
{
    int i;
    qa_real e;
    if (!o || !xc) return;
    e = qa_isfinite(y) ? y - o->x[0] : QA_R(0.0);
    for (i = 0; i < o->n; i++) xc[i] = o->x[i] + o->md[i] * e;
}

void qa_gpio_set_state(qa_gpio *o, const qa_real x[])
{
    int i;
    if (!o || !x) return;
    for (i = 0; i < o->n; i++) o->x[i] = qa_isfinite(x[i]) ? x[i] : QA_R(0.0);
}

void qa_gpio_step(qa_gpio *o, qa_real y, qa_real u)
{
    qa_real xn[QA_GPIO_MAX_N];
    int i, j, n;
    if (!o) return;
    n = o->n;
    if (!qa_isfinite(u)) u = 0;
    if (!qa_isfinite(y)) y = o->x[0]; /* dropout: no correction */
    for (i = 0; i < n; i++) {
        qa_real s = o->bd[i] * u + o->ld[i] * y;
        for (j = 0; j < n; j++) s += o->ad[i * QA_GPIO_MAX_N + j] * o->x[j];
        xn[i] = qa_clamp(s, -QA_STATE_LIMIT, QA_STATE_LIMIT);
        if (!qa_isfinite(xn[i])) xn[i] = 0;
    }
    for (i = 0; i < n; i++) o->x[i] = xn[i];
}

void qa_gpio_plant(const qa_gpio *o, qa_real phi[], qa_real gamma[])
{
    if (!o || !phi || !gamma) return;
    chain_sampled(o->n, o->dt, phi, QA_GPIO_MAX_N, gamma);
}

void qa_gpio_predict(const qa_gpio *o, qa_real x[], qa_real u)
{
    qa_real phi[QA_GPIO_MAX_N * QA_GPIO_MAX_N], gam[QA_GPIO_MAX_N], xn[QA_GPIO_MAX_N];
    int i, j, n;
    if (!o || !x) return;
    n = o->n;
    if (!qa_isfinite(u)) u = 0;
    qa_gpio_plant(o, phi, gam);
    for (i = 0; i < n; i++) {
        qa_real s = gam[i] * u;
        for (j = 0; j < n; j++) s += phi[i * QA_GPIO_MAX_N + j] * x[j];
        xn[i] = qa_clamp(s, -QA_STATE_LIMIT, QA_STATE_LIMIT);
        if (!qa_isfinite(xn[i])) xn[i] = 0;
    }
    for (i = 0; i < n; i++) x[i] = xn[i];
}

int qa_gpio_error_charpoly(const qa_gpio *o, qa_real c[])
{
    /* Faddeev–LeVerrier: c(z) = det(zI − ad), c[n] = 1 */
    qa_real mk[QA_GPIO_MAX_N * QA_GPIO_MAX_N], am[QA_GPIO_MAX_N * QA_GPIO_MAX_N];
    qa_real a[QA_GPIO_MAX_N * QA_GPIO_MAX_N];
    int n, i, j, k, l;
    if (!o || !c) return QA_ERR_NULL;
    n = o->n;
    for (i = 0; i < n; i++)
        for (j = 0; j < n; j++) a[i * n + j] = o->ad[i * QA_GPIO_MAX_N + j];
    for (i = 0; i < n * n; i++) mk[i] = 0;
    c[n] = QA_R(1.0);
    for (k = 1; k <= n; k++) {
        qa_real tr = 0;
        /* M_k = A M_{k-1} + c_{n-k+1} I */
        for (i = 0; i < n; i++)
            for (j = 0; j < n; j++) {
                qa_real s = 0;
                for (l = 0; l < n; l++) s += a[i * n + l] * mk[l * n + j];
                am[i * n + j] = s;
            }
        for (i = 0; i < n; i++) am[i * n + i] += c[n - k + 1];
        for (i = 0; i < n * n; i++) mk[i] = am[i];
        /* c_{n-k} = −tr(A M_k) / k */
        for (i = 0; i < n; i++)
            for (l = 0; l < n; l++) tr += a[i * n + l] * mk[l * n + i];
        c[n - k] = -tr / (qa_real)k;
    }
    return QA_OK;
}
