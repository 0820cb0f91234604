/* Batch intersection of K targets from C cameras with statistics (thesis §8.1.5, §8.3;
 * Eq. 2.24-2.28 with unit weights): the native form of spg/geometry/intersection_kernel.py.
 *
 * Per target, in one pass and without allocation (the caller passes every buffer):
 *   1. the linear solution: each ray gives (x·p3 − p1)·X̃ = 0 and (y·p3 − p2)·X̃ = 0, each row
 *      scaled to unit length;
 *   2. Gauss-Newton on the image residuals v = computed − observed (Eq. 2.28): N = JᵀJ
 *      (Eq. 2.24), N·δ = Jᵀv, X ← X − δ (Eq. 2.25), with the convergence test of
 *      intersection_kernel.remaining() (the estimated distance left to the solution);
 *   3. Qxx = N⁻¹ from the adjugate (Eq. 2.26), σ̂0 = sqrt(vᵀv / (2·rays − 3)) (Eq. 2.27), the
 *      covariance σ²·Qxx and the standard deviations, the residuals at the final point;
 *   4. the condition number of the equilibrated normals D⁻¹·N·D⁻¹ (cyclic Jacobi).
 * The operations and their order are those of the numpy kernel, so that the results agree to
 * rounding (the numpy path uses BLAS products and LAPACK's eigvalsh, which differ in the last
 * bits; the condition numbers differ by about eps·condition, as any two eigensolvers do).
 *
 * Layout (C order, float64 unless stated):
 *   P (C, 3, 4) projection matrices onto ideal image mm; ideal (C, K, 2) image mm, read only
 *   where seen; seen (C, K) uint8, or NULL when every camera saw every target.
 *   out (K·(26 + 2C)): points (K, 3) | cofactor (K, 3, 3) | covariance (K, 3, 3) | std (K, 3)
 *     | sigma0 (K) | condition (K) | residuals (C, K, 2)
 *   iout (4·K) int64: status code (K) | dof (K) | rays (K) | iterations (K)
 *   scratch (5·C): the caller's working space for one target's rays.
 * a_priori_sigma > 0: the covariance is a_priori_sigma²·Qxx, otherwise σ̂0²·Qxx.
 * Returns 0, or -1 for an invalid argument (fewer than 2 cameras, K < 0, a NULL buffer).
 * Status codes (intersection.TargetStatus order): 0 intersected, 1 not seen, 2 one ray,
 * 3 degenerate, 4 not converged.  Targets not intersected get NaN points, statistics and
 * residuals and dof 0; their iterations and condition number are kept.
 */

#include <float.h>
#include <math.h>
#include <stddef.h>
#include <stdint.h>

#define INTERSECTED 0
#define NOT_SEEN 1
#define ONE_RAY 2
#define DEGENERATE 3
#define NOT_CONVERGED 4

/* The 4 × 4 moment matrix M = Σ_rays [J | v]ᵀ[J | v] and its N block's adjugate (Eq. 2.24). */
typedef struct {
    double m[4][4];
    double adj[3][3];
    double det;
} normals;

static void zero_moments(normals *n)
{
    for (int i = 0; i < 4; i++)
        for (int j = 0; j < 4; j++)
            n->m[i][j] = 0.0;
}

static void add_row(normals *n, const double r[4])
{
    for (int i = 0; i < 4; i++)
        for (int j = i; j < 4; j++)
            n->m[i][j] += r[i] * r[j];
}

/* Mirror the upper triangle, then adj N and det N (intersection_kernel.adjugate). */
static void finish(normals *n)
{
    for (int i = 1; i < 4; i++)
        for (int j = 0; j < i; j++)
            n->m[i][j] = n->m[j][i];
    for (int i = 0; i < 3; i++) {
        for (int j = 0; j < 3; j++) {
            int i1 = (i + 1) % 3, i2 = (i + 2) % 3, j1 = (j + 1) % 3, j2 = (j + 2) % 3;
            n->adj[i][j] = n->m[j1][i1] * n->m[j2][i2] - n->m[j1][i2] * n->m[j2][i1];
        }
    }
    n->det = n->m[0][0] * n->adj[0][0] + n->m[0][1] * n->adj[1][0] + n->m[0][2] * n->adj[2][0];
}

/* x = adj·g / det with g = Jᵀv = M[:3, 3] (intersection_kernel.solve3). */
static void solve(const normals *n, double x[3])
{
    for (int i = 0; i < 3; i++)
        x[i] = (n->adj[i][0] * n->m[0][3] + n->adj[i][1] * n->m[1][3] + n->adj[i][2] * n->m[2][3])
               / n->det;
}

/* Eigenvalues of a symmetric 3 × 3 matrix (overwritten) by cyclic Jacobi rotations, which keep
 * small eigenvalues of an equilibrated matrix accurate; returns 0 if it did not settle. */
static int eigenvalues3(double a[3][3], double ev[3])
{
    static const int P[3] = {0, 0, 1}, Q[3] = {1, 2, 2};
    int settled = 0;
    for (int sweep = 0; sweep < 60 && !settled; sweep++) {
        settled = 1;
        for (int r = 0; r < 3; r++) {
            int p = P[r], q = Q[r], o = 3 - p - q;
            double apq = a[p][q];
            /* negligible against the diagonal: |apq| ≤ eps·sqrt(|app·aqq|), squared */
            if (apq * apq <= DBL_EPSILON * DBL_EPSILON * fabs(a[p][p] * a[q][q]))
                continue;
            settled = 0;
            double theta = (a[q][q] - a[p][p]) / (2.0 * apq);
            double t = fabs(theta) > 1e150 ? 0.5 / theta
                                           : copysign(1.0, theta) / (fabs(theta) + sqrt(theta * theta + 1.0));
            double c = 1.0 / sqrt(t * t + 1.0), s = t * c;
            a[p][p] -= t * apq;
            a[q][q] += t * apq;
            a[p][q] = a[q][p] = 0.0;
            double aop = a[o][p], aoq = a[o][q];
            a[o][p] = a[p][o] = c * aop - s * aoq;
            a[o][q] = a[q][o] = s * aop + c * aoq;
        }
    }
    for (int i = 0; i < 3; i++)
        ev[i] = a[i][i];
    return settled;
}

/* Condition number of D⁻¹·N·D⁻¹, D = sqrt(diag N) (intersection_kernel.condition_numbers). */
static double condition(const normals *n)
{
    double d[3], inv[3], a[3][3], ev[3];
    for (int i = 0; i < 3; i++) {
        d[i] = sqrt(n->m[i][i]);
        if (!(d[i] > 0.0))
            return INFINITY;
        inv[i] = 1.0 / d[i];
    }
    for (int i = 0; i < 3; i++) {
        for (int j = 0; j < 3; j++) {
            a[i][j] = n->m[i][j] * (inv[i] * inv[j]);
            if (!isfinite(a[i][j]))
                return INFINITY;
        }
    }
    if (!eigenvalues3(a, ev))
        return INFINITY;
    double lo = fmin(ev[0], fmin(ev[1], ev[2])), hi = fmax(ev[0], fmax(ev[1], ev[2]));
    return lo > 0.0 ? hi / lo : INFINITY;
}

/* One target's rays: the image coordinates (0 where unseen) and the mask (1 seen, 0 not). */
typedef struct {
    const double *P; /* (C, 3, 4) */
    int64_t C;
    const double *x; /* (C, 2) for this target */
    const double *m; /* (C) */
    int masked;      /* 0: every camera saw it (the mask is all ones) */
} rays_of;

/* The linear solution (intersection_kernel.Kernel.linear) into n and X. */
static void linear(const rays_of *t, normals *n, double X[3])
{
    zero_moments(n);
    for (int64_t c = 0; c < t->C; c++) {
        const double *p = t->P + 12 * c;
        for (int a = 0; a < 2; a++) {
            double xa = t->x[2 * c + a], r[4];
            for (int j = 0; j < 3; j++)
                r[j] = xa * p[8 + j] - p[4 * a + j];
            r[3] = p[4 * a + 3] - xa * p[11];
            double scale = 1.0 / sqrt(r[0] * r[0] + r[1] * r[1] + r[2] * r[2]);
            if (t->masked)
                scale *= t->m[c];
            for (int j = 0; j < 4; j++)
                r[j] *= scale;
            add_row(n, r);
        }
    }
    finish(n);
    solve(n, X);
}

/* Residuals v = computed − observed (C, 2) at X (Eq. 2.28), and with J the moments into n
 * (intersection_kernel.Kernel.linearise) when n is not NULL. */
static void linearise(const rays_of *t, const double X[3], normals *n, double *v)
{
    if (n != NULL)
        zero_moments(n);
    for (int64_t c = 0; c < t->C; c++) {
        const double *p = t->P + 12 * c;
        double h[3];
        for (int i = 0; i < 3; i++)
            h[i] = p[4 * i] * X[0] + p[4 * i + 1] * X[1] + p[4 * i + 2] * X[2] + p[4 * i + 3];
        double w = h[2];
        double scale = t->masked ? t->m[c] / w : 1.0 / w;
        for (int a = 0; a < 2; a++) {
            double uv = h[a] / w, r[4];
            r[3] = uv - t->x[2 * c + a];
            if (t->masked)
                r[3] *= t->m[c];
            v[2 * c + a] = r[3];
            if (n == NULL)
                continue;
            /* ∂(p_a·X̃ / p3·X̃)/∂X = (p_a − u_a·p3) / (p3·X̃) */
            for (int j = 0; j < 3; j++)
                r[j] = (p[4 * a + j] - uv * p[8 + j]) * scale;
            add_row(n, r);
        }
    }
    if (n != NULL)
        finish(n);
}

int spg_intersect_batch(int64_t C, int64_t K, const double *P, const double *ideal,
                        const uint8_t *seen, int64_t max_iterations, double tolerance,
                        double max_condition, double a_priori_sigma, double *scratch,
                        double *out, int64_t *iout)
{
    /* scratch (5C): one target's image coordinates (2C), residuals (2C) and mask (C). */
    if (C < 2 || K < 0 || P == NULL || ideal == NULL || scratch == NULL || out == NULL
        || iout == NULL)
        return -1;
    double *x_buf = scratch, *v_buf = scratch + 2 * C, *m_buf = scratch + 4 * C;
    double *points = out, *cofactor = points + 3 * K, *covariance = cofactor + 9 * K;
    double *std = covariance + 9 * K, *sigma0 = std + 3 * K, *cond = sigma0 + K;
    double *residuals = cond + K;
    int64_t *code = iout, *dof = iout + K, *nrays = iout + 2 * K, *iterations = iout + 3 * K;
    rays_of t = {P, C, x_buf, m_buf, 0};

    for (int64_t k = 0; k < K; k++) {
        int64_t rays = 0;
        for (int64_t c = 0; c < C; c++) {
            int s = seen == NULL || seen[c * K + k] != 0;
            rays += s;
            m_buf[c] = s ? 1.0 : 0.0;
            x_buf[2 * c] = s ? ideal[2 * (c * K + k)] : 0.0;
            x_buf[2 * c + 1] = s ? ideal[2 * (c * K + k) + 1] : 0.0;
        }
        t.masked = rays < C;
        nrays[k] = rays;
        iterations[k] = 0;
        double X[3] = {NAN, NAN, NAN}, s0 = NAN, q[3][3];
        int64_t status;
        cond[k] = NAN;
        if (rays < 2) {
            status = rays == 0 ? NOT_SEEN : ONE_RAY;
        } else {
            normals n; /* after the loop: the last linearisation's (when ever) */
            linear(&t, &n, X);
            int alive = isfinite(X[0] + X[1] + X[2]), converged = 0, todo = alive, ever = 0;
            double previous = INFINITY;
            for (int64_t it = 0; it < max_iterations && todo; it++) {
                double delta[3];
                linearise(&t, X, &n, v_buf);
                solve(&n, delta);
                int finite = isfinite(delta[0] + delta[1] + delta[2] + n.m[3][3]);
                double step = sqrt(delta[0] * delta[0] + delta[1] * delta[1] + delta[2] * delta[2]);
                ever = 1;
                for (int i = 0; i < 3; i++)
                    X[i] -= delta[i];
                iterations[k] += 1;
                double limit = tolerance * (1.0 + sqrt(X[0] * X[0] + X[1] * X[1] + X[2] * X[2]));
                double left = step;
                if (it > 0) {
                    double rho = step / previous;
                    if (!(rho >= 0.5))
                        left = step * rho / (1.0 - rho);
                }
                converged = finite && left <= limit;
                previous = step;
                alive = alive && finite;
                todo = finite && !converged;
            }
            if (alive)
                cond[k] = ever ? condition(&n) : INFINITY;
            for (int i = 0; i < 3; i++)
                for (int j = 0; j < 3; j++)
                    q[i][j] = ever ? n.adj[i][j] / n.det : NAN; /* Eq. 2.26 */
            linearise(&t, X, NULL, v_buf);
            double vv = 0.0;
            for (int64_t r = 0; r < 2 * C; r++)
                vv += v_buf[r] * v_buf[r];
            s0 = sqrt(vv / (double)(2 * rays - 3)); /* Eq. 2.27 */
            int ok = cond[k] <= max_condition;      /* false where NaN */
            status = ok && converged ? INTERSECTED : ok ? NOT_CONVERGED : DEGENERATE;
        }
        code[k] = status;
        double *vk = residuals + 2 * k;
        if (status != INTERSECTED) {
            for (int i = 0; i < 3; i++) {
                points[3 * k + i] = NAN;
                std[3 * k + i] = NAN;
            }
            for (int i = 0; i < 9; i++)
                cofactor[9 * k + i] = covariance[9 * k + i] = NAN;
            sigma0[k] = NAN;
            dof[k] = 0;
            for (int64_t c = 0; c < C; c++)
                vk[2 * c * K] = vk[2 * c * K + 1] = NAN;
            continue;
        }
        double scale2 = a_priori_sigma > 0.0 ? a_priori_sigma * a_priori_sigma : s0 * s0;
        for (int i = 0; i < 3; i++) {
            points[3 * k + i] = X[i];
            for (int j = 0; j < 3; j++) {
                cofactor[9 * k + 3 * i + j] = q[i][j];
                covariance[9 * k + 3 * i + j] = q[i][j] * scale2;
            }
            std[3 * k + i] = sqrt(covariance[9 * k + 4 * i]);
        }
        sigma0[k] = s0;
        dof[k] = 2 * rays - 3;
        for (int64_t c = 0; c < C; c++) {
            int s = m_buf[c] > 0.0;
            vk[2 * c * K] = s ? v_buf[2 * c] : NAN;
            vk[2 * c * K + 1] = s ? v_buf[2 * c + 1] : NAN;
        }
    }
    return 0;
}
