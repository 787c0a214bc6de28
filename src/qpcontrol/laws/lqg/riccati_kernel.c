/* The compiled Riccati path of qpcontrol (qpcontrol/laws/lqg/_compiled.py): the backward pass over the whole
 * horizon and the closed-loop rollout, for any n, m given at run time.
 *
 * One step (module docstring of qpcontrol.laws.lqg.riccati), V = V_{t+1}:
 *   M = V [A B],  w = V a - v        (n x p, p = n + m)
 *   G = B' M = [B'VA | B'VB],  B'w   (m x p)
 *   S = H + B'VB = L L'              (Cholesky, m x m)
 *   [K | -k] = S^{-1} [B'VA | B'w]   (two triangular solves)
 *   V_t = R + A'(VA) - (B'VA)' K     (upper triangle, mirrored)
 *   v_t = r - A'w + K'(B'w),  c_t = c_{t+1} + tr(VQ) + a'w - a'v + k'(B'w).
 *
 * The products go through one register-tiled kernel (6 rows x 8 columns of accumulators, the column loop of
 * fixed length so that the compiler vectorises it) over zero-padded work arrays, so nothing here needs n or
 * m at compile time; given them (-DQPC_N, -DQPC_M, below) every loop bound is a constant. Matrices are
 * numpy's row-major layout. Built without -ffast-math: the compiler may not reassociate sums, so a
 * specialised build does the generic build's arithmetic up to the unrolling of a few loops.
 */
#include <stddef.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>
#include <math.h>

#ifndef QPC_TR
#define QPC_TR 6 /* tile rows */
#endif
#ifndef QPC_TC
#define QPC_TC 8 /* tile columns */
#endif

/* Built with -DQPC_N=<n> -DQPC_M=<m>, the kernel is specialised: n and m are compile-time constants in the
 * entry points (a call with other sizes returns -2), and the helpers are inlined into them, so that every
 * loop bound below is a constant the compiler unrolls and vectorises. */
#ifdef QPC_N
#define QPC_HELPER static inline __attribute__((always_inline))
#else
#define QPC_HELPER static
#endif

static size_t qpc_round(size_t x, size_t k) { return (x + k - 1) / k * k; }

/* non-finite test on the bit pattern (unaffected by -ffinite-math-only), without early exit so that it vectorises */
QPC_HELPER int qpc_nonfinite(const double* x, size_t len)
{
    uint64_t bad = 0;
    for (size_t i = 0; i < len; ++i) {
        uint64_t b;
        memcpy(&b, x + i, sizeof b);
        bad |= (uint64_t)((b & 0x7ff0000000000000ULL) == 0x7ff0000000000000ULL);
    }
    return bad != 0;
}

/* sum_i x[i] y[i] in QPC_TC independent partial sums (no dependency chain on one accumulator) */
QPC_HELPER double qpc_dot(const double* x, const double* y, size_t len)
{
    double part[QPC_TC] = {0};
    size_t i = 0;
    for (; i + QPC_TC <= len; i += QPC_TC)
        for (int q = 0; q < QPC_TC; ++q) part[q] += x[i + q] * y[i + q];
    double s = 0.0;
    for (; i < len; ++i) s += x[i] * y[i];
    for (int q = 0; q < QPC_TC; ++q) s += part[q];
    return s;
}

/* QPC_VL doubles as one value: GCC/Clang vector extensions, lowered to the target's vector unit (AVX-512/AVX2
 * with -march=native, SSE2 or NEON otherwise); aligned(8) so that loads and stores need no vector alignment.
 * A tile is QPC_TR rows x QPC_TC columns (QPC_NV vectors per row); a last column block of at most QPC_TC / 2
 * columns takes a half tile (QPC_HNV vectors of QPC_HL lanes per row). */
#ifndef QPC_VL /* one vector register of the target: 8 lanes with AVX-512, 4 with AVX/AVX2, 2 otherwise (SSE2, NEON) */
#if defined(__AVX512F__)
#define QPC_VL 8
#elif defined(__AVX__)
#define QPC_VL 4
#else
#define QPC_VL 2
#endif
#endif
#define QPC_NV (QPC_TC / QPC_VL)
#define QPC_HL (QPC_VL < QPC_TC / 2 ? QPC_VL : QPC_TC / 2)
#define QPC_HNV (QPC_TC / 2 / QPC_HL)
typedef double qpc_vec __attribute__((vector_size(QPC_VL * sizeof(double)), aligned(8)));
typedef double qpc_hvec __attribute__((vector_size(QPC_HL * sizeof(double)), aligned(8)));

/* one tile: C[i0 + ii, j0 + jj] (+)= alpha sum_k ar[ii][k * ak] X[k, j0 + jj], NVEC vectors of type VT per row */
#define QPC_TILE(VT, LANES, NVEC)                                                                        \
    do {                                                                                                 \
        VT acc[QPC_TR][NVEC];                                                                            \
        for (int ii = 0; ii < QPC_TR; ++ii)                                                              \
            for (int q = 0; q < NVEC; ++q) acc[ii][q] = (VT){0};                                         \
        const double* xk = X + j0;                                                                       \
        for (int k = 0; k < kdim; ++k, xk += ldx) {                                                      \
            VT x[NVEC];                                                                                  \
            for (int q = 0; q < NVEC; ++q) x[q] = *(const VT*)(xk + q * LANES);                          \
            const ptrdiff_t o = (ptrdiff_t)k * ak;                                                       \
            for (int ii = 0; ii < QPC_TR; ++ii) {                                                        \
                const double s = ar[ii][o];                                                              \
                for (int q = 0; q < NVEC; ++q) acc[ii][q] += s * x[q];                                   \
            }                                                                                            \
        }                                                                                                \
        for (int ii = 0; ii < QPC_TR && i0 + ii < rows; ++ii) {                                          \
            VT* cp = (VT*)(C + (size_t)(i0 + ii) * ldc + j0);                                            \
            for (int q = 0; q < NVEC; ++q) cp[q] = accumulate ? cp[q] + alpha * acc[ii][q] : alpha * acc[ii][q]; \
        }                                                                                                \
    } while (0)

/* C[i, j] = alpha * sum_k op(i, k) X[k, j] (+ C[i, j] if accumulate) for i < rows, j < cols, with
 * op(i, k) = a[i * ai + k * ak]. X and C have leading dimensions ldx, ldc that are multiples of QPC_TC and
 * at least round(cols); C is written up to round(cols) (or round(cols, QPC_TC / 2)). With `upper`, only the
 * column tiles that reach the diagonal or beyond are formed (enough for the upper triangle of a symmetric
 * result). A tile of accumulators stays in registers over the k loop. */
QPC_HELPER void qpc_gemm(int rows, int cols, int kdim, const double* a, ptrdiff_t ai, ptrdiff_t ak,
                     const double* X, size_t ldx, double* C, size_t ldc, double alpha, int accumulate, int upper)
{
    for (int i0 = 0; i0 < rows; i0 += QPC_TR) {
        const double* ar[QPC_TR];
        for (int ii = 0; ii < QPC_TR; ++ii) /* clamp: rows past the end repeat the last one, results dropped */
            ar[ii] = a + (ptrdiff_t)(i0 + ii < rows ? i0 + ii : rows - 1) * ai;
        for (int j0 = upper ? (i0 / QPC_TC) * QPC_TC : 0; j0 < cols; j0 += QPC_TC) {
            if (cols - j0 <= QPC_TC / 2)
                QPC_TILE(qpc_hvec, QPC_HL, QPC_HNV);
            else
                QPC_TILE(qpc_vec, QPC_VL, QPC_NV);
        }
    }
}

/* S = L L' in place (lower triangle, row-major m x m); 0 on success, 1 if a pivot is not positive */
QPC_HELPER int qpc_cholesky(int m, double* S)
{
    for (int j = 0; j < m; ++j) {
        double d = S[j * m + j];
        for (int p = 0; p < j; ++p) d -= S[j * m + p] * S[j * m + p];
        if (!(d > 0.0)) return 1;
        d = sqrt(d);
        S[j * m + j] = d;
        for (int i = j + 1; i < m; ++i) {
            double s = S[i * m + j];
            for (int p = 0; p < j; ++p) s -= S[i * m + p] * S[j * m + p];
            S[i * m + j] = s / d;
        }
    }
    return 0;
}

/* Y <- (L L')^{-1} Y for Y (m x cols, leading dimension ldy), row operations over the columns */
QPC_HELPER void qpc_cholesky_solve(int m, const double* L, double* Y, int cols, size_t ldy)
{
    for (int i = 0; i < m; ++i) {
        double* yi = Y + (size_t)i * ldy;
        for (int l = 0; l < i; ++l) {
            const double f = L[i * m + l];
            const double* yl = Y + (size_t)l * ldy;
            for (int j = 0; j < cols; ++j) yi[j] -= f * yl[j];
        }
        const double inv = 1.0 / L[i * m + i];
        for (int j = 0; j < cols; ++j) yi[j] *= inv;
    }
    for (int i = m - 1; i >= 0; --i) {
        double* yi = Y + (size_t)i * ldy;
        for (int l = i + 1; l < m; ++l) {
            const double f = L[l * m + i];
            const double* yl = Y + (size_t)l * ldy;
            for (int j = 0; j < cols; ++j) yi[j] -= f * yl[j];
        }
        const double inv = 1.0 / L[i * m + i];
        for (int j = 0; j < cols; ++j) yi[j] *= inv;
    }
}

static double* qpc_zeros(size_t count)
{
    const size_t bytes = qpc_round(count * sizeof(double) + 64, 64);
    double* p = aligned_alloc(64, bytes);
    if (p) memset(p, 0, bytes);
    return p;
}

/* Backward pass over t = T-1 ... 0 (A, B, R, H, Q: numpy (T[+1], ., .) row-major stacks).
 * Returns 0; t + 1 for the first stage t (counting backwards) whose S_t has a non-positive pivot or whose
 * V_t, v_t, c_t, K_t or k_t is not finite (V[t+1] is then finite); -1 if memory ran out; -2 if a specialised
 * kernel is called with other sizes. */
int riccati_horizon(int T, int n_, int m_, const double* A, const double* a, const double* B,
                    const double* R, const double* r, const double* H, const double* Q,
                    double* V, double* v, double* c, double* K, double* k)
{
#ifdef QPC_N
    if (n_ != QPC_N || m_ != QPC_M) return -2;
    enum { n = QPC_N, m = QPC_M };
#else
    const int n = n_, m = m_;
#endif
    const int p = n + m;
    const size_t ldp = qpc_round((size_t)p, QPC_TC), ldn = qpc_round((size_t)n, QPC_TC);
    const size_t nn = (size_t)n * n, nm = (size_t)n * m, mm = (size_t)m * m;
    double* X = qpc_zeros((size_t)n * ldp);  /* [A B] */
    double* M = qpc_zeros((size_t)n * ldp);  /* V [A B] */
    double* G = qpc_zeros((size_t)m * ldp);  /* B' M */
    double* Y = qpc_zeros((size_t)m * ldp);  /* [K | -k] */
    double* Kw = qpc_zeros((size_t)m * ldn); /* K, padded */
    double* W = qpc_zeros((size_t)n * ldn);  /* V_t, padded */
    double* L = qpc_zeros(mm);
    double* w = qpc_zeros((size_t)n);        /* V a - v */
    double* bw = qpc_zeros((size_t)m);       /* B' w */
    int status = 0;
    if (!X || !M || !G || !Y || !Kw || !W || !L || !w || !bw) { status = -1; goto done; }
    memcpy(V + (size_t)T * nn, R + (size_t)T * nn, sizeof(double) * nn);
    memcpy(v + (size_t)T * n, r + (size_t)T * n, sizeof(double) * n);
    c[T] = 0.0;
    for (int t = T - 1; t >= 0; --t) {
        const double *At = A + (size_t)t * nn, *Bt = B + (size_t)t * nm, *at = a + (size_t)t * n;
        const double *Vn = V + (size_t)(t + 1) * nn, *vn = v + (size_t)(t + 1) * n;
        const double *Rt = R + (size_t)t * nn, *Ht = H + (size_t)t * mm, *Qt = Q + (size_t)t * nn;
        double *Vt = V + (size_t)t * nn, *vt = v + (size_t)t * n, *Kt = K + (size_t)t * nm, *kt = k + (size_t)t * m;
        for (int i = 0; i < n; ++i) {
            double* xi = X + (size_t)i * ldp;
            memcpy(xi, At + (size_t)i * n, sizeof(double) * n);
            memcpy(xi + n, Bt + (size_t)i * m, sizeof(double) * m);
        }
        qpc_gemm(n, p, n, Vn, n, 1, X, ldp, M, ldp, 1.0, 0, 0);           /* M = V [A B] */
        for (int i = 0; i < n; ++i) w[i] = qpc_dot(Vn + (size_t)i * n, at, (size_t)n) - vn[i]; /* w = V a - v */
        qpc_gemm(m, p, n, Bt, 1, m, M, ldp, G, ldp, 1.0, 0, 0);           /* G = B' M */
        for (int j = 0; j < m; ++j) bw[j] = 0.0;
        for (int i = 0; i < n; ++i)
            for (int j = 0; j < m; ++j) bw[j] += Bt[(size_t)i * m + j] * w[i];  /* B' w */
        for (int i = 0; i < m; ++i)
            for (int j = 0; j < m; ++j) L[i * m + j] = Ht[i * m + j] + G[(size_t)i * ldp + n + j];
        if (qpc_cholesky(m, L)) { status = t + 1; break; }
        for (int i = 0; i < m; ++i) {
            memcpy(Y + (size_t)i * ldp, G + (size_t)i * ldp, sizeof(double) * n);
            Y[(size_t)i * ldp + n] = bw[i];
        }
        qpc_cholesky_solve(m, L, Y, n + 1, ldp);                           /* [K | -k] */
        for (int i = 0; i < m; ++i) {
            memcpy(Kt + (size_t)i * n, Y + (size_t)i * ldp, sizeof(double) * n);
            memcpy(Kw + (size_t)i * ldn, Y + (size_t)i * ldp, sizeof(double) * n);
            kt[i] = -Y[(size_t)i * ldp + n];
        }
        for (int i = 0; i < n; ++i) memcpy(W + (size_t)i * ldn, Rt + (size_t)i * n, sizeof(double) * n);
        qpc_gemm(n, n, n, At, 1, n, M, ldp, W, ldn, 1.0, 1, 1);           /* + A'(VA) */
        qpc_gemm(n, n, m, G, 1, (ptrdiff_t)ldp, Kw, ldn, W, ldn, -1.0, 1, 1); /* - (B'VA)' K */
        for (int i = 0; i < n; ++i) {
            Vt[(size_t)i * n + i] = W[(size_t)i * ldn + i];
            for (int j = i + 1; j < n; ++j) {
                const double e = W[(size_t)i * ldn + j];
                Vt[(size_t)i * n + j] = e;
                Vt[(size_t)j * n + i] = e;
            }
        }
        /* v_t = r - A'w + K'(B'w); c_t */
        memcpy(vt, r + (size_t)t * n, sizeof(double) * n);
        double ct = 0.0;
        for (int i = 0; i < n; ++i) {
            const double wi = w[i];
            const double* Ai = At + (size_t)i * n;
            for (int j = 0; j < n; ++j) vt[j] -= Ai[j] * wi;
            ct += at[i] * (wi - vn[i]);
        }
        for (int i = 0; i < m; ++i) {
            const double* Ki = Kt + (size_t)i * n;
            for (int j = 0; j < n; ++j) vt[j] += Ki[j] * bw[i];
            ct += kt[i] * bw[i];
        }
        c[t] = c[t + 1] + qpc_dot(Vn, Qt, nn) + ct; /* tr(V Q), V and Q symmetric */
        if (qpc_nonfinite(Vt, nn) || qpc_nonfinite(vt, n) || qpc_nonfinite(Kt, nm) || qpc_nonfinite(kt, m)
            || qpc_nonfinite(c + t, 1)) {
            status = t + 1;
            break;
        }
    }
done:
    free(X); free(M); free(G); free(Y); free(Kw); free(W); free(L); free(w); free(bw);
    return status;
}

/* closed loop u_t = -K_t x_t + k_t, x_{t+1} = A_t x_t + a_t + B_t u_t (matrices row-major);
   returns the realised cost sum_t x'R x - 2 r'x + u'H u (R, H symmetric) */
double rollout(int T, int n_, int m_, const double* A, const double* a, const double* B,
               const double* K, const double* k, const double* R, const double* r, const double* H,
               double* x, double* u)
{
#ifdef QPC_N
    if (n_ != QPC_N || m_ != QPC_M) return NAN;
    enum { n = QPC_N, m = QPC_M };
#else
    const int n = n_, m = m_;
#endif
    double cost = 0.0;
    for (int t = 0; t < T; ++t) {
        const double* At = A + (size_t)t * n * n; const double* Bt = B + (size_t)t * n * m;
        const double* Kt = K + (size_t)t * n * m;
        const double* xt = x + (size_t)t * n; double* ut = u + (size_t)t * m; double* xn = x + (size_t)(t + 1) * n;
        for (int i = 0; i < m; ++i) ut[i] = k[(size_t)t * m + i] - qpc_dot(Kt + (size_t)i * n, xt, (size_t)n);
        for (int i = 0; i < n; ++i)
            xn[i] = a[(size_t)t * n + i] + qpc_dot(At + (size_t)i * n, xt, (size_t)n)
                    + qpc_dot(Bt + (size_t)i * m, ut, (size_t)m);
    }
    for (int t = 0; t <= T; ++t) {
        const double* xt = x + (size_t)t * n; const double* Rt = R + (size_t)t * n * n;
        for (int i = 0; i < n; ++i) cost += xt[i] * (qpc_dot(Rt + (size_t)i * n, xt, (size_t)n) - 2.0 * r[(size_t)t * n + i]);
        if (t < T) {
            const double* ut = u + (size_t)t * m; const double* Ht = H + (size_t)t * m * m;
            for (int i = 0; i < m; ++i) cost += ut[i] * qpc_dot(Ht + (size_t)i * m, ut, (size_t)m);
        }
    }
    return cost;
}
