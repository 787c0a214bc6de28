/* The horizon loop and the closed-loop rollout of qpcontrol's compiled Riccati path.
 *
 * Compiled after the CasADi-generated `riccati_step` (one Riccati step of fixed size n, m; see
 * qpcontrol/laws/lqg/_compiled.py): the two are concatenated into one translation unit.
 * Matrices are numpy's row-major layout; K leaves row-major.
 */
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

/* non-finite test on the bit pattern: unaffected by -ffinite-math-only */
static int qpc_nonfinite(const double* x, size_t len)
{
    for (size_t i = 0; i < len; ++i) {
        uint64_t b;
        memcpy(&b, x + i, sizeof b);
        if ((b & 0x7ff0000000000000ULL) == 0x7ff0000000000000ULL) return 1;
    }
    return 0;
}

/* Backward pass over t = T-1 ... 0.  Returns 0, or t + 1 for the first stage t (counting
 * backwards) whose V_t, v_t, c_t, K_t or k_t is not finite, or -1 if the step itself failed. */
int riccati_horizon(int T, int n, int m, const double* At, const double* a, const double* Bt,
                    const double* R, const double* r, const double* H, const double* Q,
                    double* V, double* v, double* c, double* Kt, double* k)
{
    casadi_int sz_arg, sz_res, sz_iw, sz_w;
    riccati_step_work(&sz_arg, &sz_res, &sz_iw, &sz_w);
    const double** arg = malloc(sizeof(double*) * (sz_arg > 9 ? sz_arg : 9));
    double** res = malloc(sizeof(double*) * (sz_res > 5 ? sz_res : 5));
    casadi_int* iw = malloc(sizeof(casadi_int) * (sz_iw > 1 ? sz_iw : 1));
    double* w = malloc(sizeof(double) * (sz_w > 1 ? sz_w : 1));
    const size_t nn = (size_t)n * n, nm = (size_t)n * m, mm = (size_t)m * m;
    double ci;
    int status = 0;
    memcpy(V + (size_t)T * nn, R + (size_t)T * nn, sizeof(double) * nn);
    memcpy(v + (size_t)T * n, r + (size_t)T * n, sizeof(double) * n);
    c[T] = 0.0;
    for (int t = T - 1; t >= 0; --t) {
        arg[0] = V + (size_t)(t + 1) * nn; arg[1] = v + (size_t)(t + 1) * n;
        arg[2] = At + (size_t)t * nn; arg[3] = a + (size_t)t * n; arg[4] = Bt + (size_t)t * nm;
        arg[5] = R + (size_t)t * nn; arg[6] = r + (size_t)t * n; arg[7] = H + (size_t)t * mm;
        arg[8] = Q + (size_t)t * nn;
        res[0] = V + (size_t)t * nn; res[1] = v + (size_t)t * n; res[2] = &ci;
        res[3] = Kt + (size_t)t * nm; res[4] = k + (size_t)t * m;
        if (riccati_step(arg, res, iw, w, 0)) { status = -1; break; }
        c[t] = c[t + 1] + ci;
        if (qpc_nonfinite(V + (size_t)t * nn, nn) || qpc_nonfinite(v + (size_t)t * n, n)
            || qpc_nonfinite(Kt + (size_t)t * nm, nm) || qpc_nonfinite(k + (size_t)t * m, m)
            || qpc_nonfinite(c + t, 1)) {
            status = t + 1;
            break;
        }
    }
    free(arg); free(res); free(iw); free(w);
    return status;
}

/* closed loop u_t = -K_t x_t + k_t, x_{t+1} = A_t x_t + a_t + B_t u_t (matrices row-major);
   returns the realised cost sum_t x'R x - 2 r'x + u'H u (R, H symmetric) */
double rollout(int T, int n, int m, const double* At, const double* a, const double* Bt,
               const double* Kt, const double* k, const double* R, const double* r, const double* H,
               double* x, double* u)
{
    double cost = 0.0;
    for (int t = 0; t < T; ++t) {
        const double* A = At + (size_t)t * n * n; const double* B = Bt + (size_t)t * n * m;
        const double* K = Kt + (size_t)t * n * m;
        const double* xt = x + (size_t)t * n; double* ut = u + (size_t)t * m; double* xn = x + (size_t)(t + 1) * n;
        for (int i = 0; i < m; ++i) {
            double s = k[(size_t)t * m + i];
            for (int j = 0; j < n; ++j) s -= K[i * n + j] * xt[j];
            ut[i] = s;
        }
        for (int i = 0; i < n; ++i) {
            double s = a[(size_t)t * n + i];
            for (int j = 0; j < n; ++j) s += A[i * n + j] * xt[j];
            for (int j = 0; j < m; ++j) s += B[i * m + j] * ut[j];
            xn[i] = s;
        }
    }
    for (int t = 0; t <= T; ++t) {
        const double* xt = x + (size_t)t * n; const double* Rt = R + (size_t)t * n * n;
        for (int i = 0; i < n; ++i) {
            double s = 0.0;
            for (int j = 0; j < n; ++j) s += Rt[i * n + j] * xt[j];
            cost += xt[i] * s - 2.0 * r[(size_t)t * n + i] * xt[i];
        }
        if (t < T) {
            const double* ut = u + (size_t)t * m; const double* Ht = H + (size_t)t * m * m;
            for (int i = 0; i < m; ++i) {
                double s = 0.0;
                for (int j = 0; j < m; ++j) s += Ht[i * m + j] * ut[j];
                cost += ut[i] * s;
            }
        }
    }
    return cost;
}
