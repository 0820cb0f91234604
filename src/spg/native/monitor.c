/* The monitoring loop's per-frame kernel (§8.5, §4.3.1): every trusted window of every camera
 * centred, then every monitored target's linearised intersection, in one call per frame.
 *
 * The numpy reference is spg/imaging/window_centring.py (WindowCentring.compute) and
 * spg/geometry/monitoring.py (LinearisedIntersections.solve); the binding that fills the plan
 * below and checks every array it points at is spg/imaging/monitor_kernel.py.
 *
 * Per ray r (camera c, threshold t, window rows r_lo..r_hi and columns c_lo..c_hi of image c,
 * inclusive), with the weight w = max(g - t, 0) for bright targets and max(t - g, 0) for dark:
 *   S0 = sum w,  S1 = sum w*(col - block_col),  S2 = sum w*(row - block_row),
 *   m3 = sum w over the window's ring (|row - win_row| == hh or |col - win_col| == hw),
 * accumulated in 64-bit integers: exact, so equal to the numpy path's exact float sums.  Then
 *   uv = (S1/S0 + base_x) * scale_x,  (S2/S0 + base_y) * scale_y   (observed - predicted mm)
 * in the numpy path's order of operations, NaN for an absent (S0 = 0) or edge (m3 > 0) ray, and
 * the row R of uv zero (padding for empty target slots).  Per target k, with x the uv rows of its
 * slots (x, y interleaved, 2n values) and Q its (3 + 2n, 2n) operator [M; I - J*M]:
 *   y = Q*x  (displacement mm, then each ray's residual),  d2 = y0*y0 + y1*y1 + y2*y2.
 * Then the point transfer (PointTransfer.update): the targets' rigid motion by Horn's closed
 * form and the displacement lengths of the tumour and entry points (see transfer_points).
 * The return value is the largest d2, NaN when any is NaN (as numpy's maximum.reduce), or
 * a negative code when the plan is inconsistent (nothing is then trusted: the caller raises).
 *
 * No allocation, no global state; every index is checked against the sizes in the plan.
 */

#include <math.h>
#include <stddef.h>
#include <stdint.h>

/* Columns of the per-ray table (int64). */
enum {
    RAY_CAMERA,
    RAY_ROW_LO,
    RAY_ROW_HI,
    RAY_COL_LO,
    RAY_COL_HI,
    RAY_BLOCK_ROW,
    RAY_BLOCK_COL,
    RAY_WIN_ROW,
    RAY_WIN_COL,
    RAY_HALF_ROWS,
    RAY_HALF_COLS,
    RAY_THRESHOLD,
    RAY_COLUMNS
};

/* Every field is 64 bits wide (int64_t or a pointer on a 64-bit platform; the binding checks
 * the platform's pointer size), so that the layout has no padding and ctypes mirrors it. */
typedef struct {
    int64_t n_cameras;
    int64_t n_rays;    /* R */
    int64_t n_targets; /* K */
    int64_t n_slots;   /* n: ray slots per target */
    int64_t bright;    /* 1: weight g - t; 0: t - g */
    const int64_t *heights; /* (C,) image rows */
    const int64_t *widths;  /* (C,) image columns (the row stride, C-contiguous uint8) */
    const uint8_t *const *images; /* (C,) this frame's image per camera, set per frame */
    const int64_t *rays;          /* (R, RAY_COLUMNS) */
    const double *geometry;       /* (R, 4): base_x, base_y, scale_x, scale_y */
    double *sums;                 /* (R, 4): S0, S1, S2, m3 */
    double *uv;                   /* (R + 1, 2) */
    const int64_t *slots;         /* (K, n): rows of uv, R for an empty slot */
    const double *operators;      /* (K, 3 + 2n, 2n) */
    double *y;                    /* (K, 3 + 2n) */
    double *distance_sq;          /* (K,) */
    int64_t n_points;             /* P: points carried along (tumour, entry) */
    const double *transfer;       /* (K, 4): the targets' reference positions - centroid, 1/K */
    const double *cross0;         /* (10,): H0 by rows, then its trace */
    const double *points;         /* (P, 3): the points' reference positions - centroid */
    double *fitted;               /* (13 + P,): fitted?, R by rows, mean d, the points' |d| */
} spg_monitor_plan;

#define SPG_MONITOR_BAD_RAY (-1.0)
#define SPG_MONITOR_BAD_SLOT (-2.0)
#define SPG_MONITOR_BAD_PLAN (-3.0)

/* Horn's closed form declines below this separation of the largest eigenvalue (p'(lambda) >=
 * SEPARATION * lambda^3), as _SEPARATION of spg/geometry/rotation.py. */
#define SEPARATION 0.25

int64_t spg_monitor_plan_size(void) { return (int64_t)sizeof(spg_monitor_plan); }

int64_t spg_monitor_ray_columns(void) { return RAY_COLUMNS; }

static int64_t distance(int64_t a, int64_t b) { return a > b ? a - b : b - a; }

/* The weight of one pixel (int32: at most 255). */
static int32_t weight(int32_t g, int32_t t, int bright) {
    const int32_t w = bright ? g - t : t - g;
    return w > 0 ? w : 0;
}

/* Sum and first moment of one window row's weights: 16-bit lanes (a weight is at most 255, an
 * offset at most 1024 in size: ray_fits), which the compiler turns into SIMD max and
 * multiply-add instructions even for the platform's baseline (SSE2: pmaxsw, pmaddwd). */
static void row_moments(const uint8_t *line, int64_t n, int16_t t, int bright, int16_t first,
                        int32_t *sum, int32_t *moment) {
    int32_t s = 0, m = 0;
    if (bright) {
        for (int64_t j = 0; j < n; ++j) {
            int16_t w = (int16_t)((int16_t)line[j] - t);
            w = w > 0 ? w : 0;
            s += w;
            m += (int32_t)w * (int32_t)(int16_t)(first + (int16_t)j);
        }
    } else {
        for (int64_t j = 0; j < n; ++j) {
            int16_t w = (int16_t)(t - (int16_t)line[j]);
            w = w > 0 ? w : 0;
            s += w;
            m += (int32_t)w * (int32_t)(int16_t)(first + (int16_t)j);
        }
    }
    *sum = s;
    *moment = m;
}

/* Whether a ray's window is inside its camera's image (and its threshold a grey value). */
static int ray_fits(const spg_monitor_plan *plan, const int64_t *ray) {
    const int64_t c = ray[RAY_CAMERA];
    if (c < 0 || c >= plan->n_cameras || plan->images[c] == NULL) {
        return 0;
    }
    const int64_t r_lo = ray[RAY_ROW_LO], r_hi = ray[RAY_ROW_HI];
    const int64_t c_lo = ray[RAY_COL_LO], c_hi = ray[RAY_COL_HI];
    /* Windows under 1024 pixels a side and offsets from the block's centre under 1024, so
     * that an offset fits 16 bits and a row's moment (< 1024 * 255 * 1024) 32 bits.  The
     * block's and the window's centres and the half sizes are bounded too (within 2^20 of the
     * window), so that no difference or sum of them in centre_ray can overflow. */
    const int64_t near = (int64_t)1 << 20;
    const int64_t hh = ray[RAY_HALF_ROWS], hw = ray[RAY_HALF_COLS];
    return r_lo >= 0 && r_lo <= r_hi && r_hi < plan->heights[c] && c_lo >= 0 && c_lo <= c_hi &&
           c_hi < plan->widths[c] && c_hi - c_lo < 1024 && r_hi - r_lo < 1024 &&
           distance(c_lo, ray[RAY_BLOCK_COL]) < 1024 && distance(c_hi, ray[RAY_BLOCK_COL]) < 1024 &&
           distance(r_lo, ray[RAY_BLOCK_ROW]) < near && distance(r_lo, ray[RAY_WIN_ROW]) < near &&
           distance(c_lo, ray[RAY_WIN_COL]) < near && hh >= 0 && hh < near && hw >= 0 &&
           hw < near && ray[RAY_THRESHOLD] >= 0 && ray[RAY_THRESHOLD] <= 255;
}

/* One ray's moments S0, S1, S2, m3 (the caller has checked ray_fits). */
static void centre_ray(const spg_monitor_plan *plan, const int64_t *ray, double *sums) {
    const int64_t c = ray[RAY_CAMERA];
    const int64_t width = plan->widths[c];
    const uint8_t *image = plan->images[c];
    const int64_t r_lo = ray[RAY_ROW_LO], r_hi = ray[RAY_ROW_HI];
    const int64_t c_lo = ray[RAY_COL_LO], c_hi = ray[RAY_COL_HI];
    const int16_t t = (int16_t)ray[RAY_THRESHOLD];
    const int64_t block_row = ray[RAY_BLOCK_ROW];
    const int16_t first = (int16_t)(c_lo - ray[RAY_BLOCK_COL]);
    const int64_t win_row = ray[RAY_WIN_ROW], win_col = ray[RAY_WIN_COL];
    const int64_t hh = ray[RAY_HALF_ROWS], hw = ray[RAY_HALF_COLS];
    const int bright = plan->bright != 0;
    /* The ring's two columns, where they fall inside the clipped window (-1: not). */
    const int64_t left = win_col - hw >= c_lo && win_col - hw <= c_hi ? win_col - hw : -1;
    const int64_t right =
        hw > 0 && win_col + hw >= c_lo && win_col + hw <= c_hi ? win_col + hw : -1;
    int64_t s0 = 0, s1 = 0, s2 = 0, m3 = 0;
    for (int64_t row = r_lo; row <= r_hi; ++row) {
        const uint8_t *line = image + row * width;
        int32_t row_sum, row_moment;
        row_moments(line + c_lo, c_hi - c_lo + 1, t, bright, first, &row_sum, &row_moment);
        s0 += row_sum;
        s1 += row_moment;
        s2 += (int64_t)row_sum * (row - block_row);
        if (distance(row, win_row) == hh) {
            m3 += row_sum; /* a top or bottom row of the window: all of it is ring */
        } else {
            if (left >= 0) {
                m3 += weight(line[left], t, bright);
            }
            if (right >= 0) {
                m3 += weight(line[right], t, bright);
            }
        }
    }
    sums[0] = (double)s0;
    sums[1] = (double)s1;
    sums[2] = (double)s2;
    sums[3] = (double)m3;
}

/* spg.geometry.rotation.proper_rotation_floats, operation for operation (Horn's quaternion
 * form of the proper rotation maximising tr(R^T * cross)); 0 where that function returns None
 * (the caller then takes the SVD), else 1 with R by rows in r. */
static int horn_rotation(const double *h, double bound, double *r) {
    const double h00 = h[0], h01 = h[1], h02 = h[2], h10 = h[3], h11 = h[4], h12 = h[5];
    const double h20 = h[6], h21 = h[7], h22 = h[8];
    const double sxx = h00, sxy = h10, sxz = h20;
    const double syx = h01, syy = h11, syz = h21;
    const double szx = h02, szy = h12, szz = h22;
    const double n00 = sxx + syy + szz;
    const double n01 = syz - szy;
    const double n02 = szx - sxz;
    const double n03 = sxy - syx;
    const double n11 = sxx - syy - szz;
    const double n12 = sxy + syx;
    const double n13 = szx + sxz;
    const double n22 = syy - sxx - szz;
    const double n23 = syz + szy;
    const double n33 = szz - sxx - syy;
    const double frob = (h00 * h00 + h01 * h01 + h02 * h02 + h10 * h10 + h11 * h11 + h12 * h12) +
                        (h20 * h20 + h21 * h21 + h22 * h22);
    const double c2 = -2.0 * frob;
    const double c1 = -8.0 * (h00 * (h11 * h22 - h12 * h21) - h01 * (h10 * h22 - h12 * h20) +
                              h02 * (h10 * h21 - h11 * h20));
    const double s0 = n00 * n11 - n01 * n01;
    const double s1 = n00 * n12 - n02 * n01;
    const double s2 = n00 * n13 - n03 * n01;
    const double s3 = n01 * n12 - n02 * n11;
    const double s4 = n01 * n13 - n03 * n11;
    const double s5 = n02 * n13 - n03 * n12;
    const double t5 = n22 * n33 - n23 * n23;
    const double t4 = n12 * n33 - n23 * n13;
    const double t3 = n12 * n23 - n22 * n13;
    const double t2 = n02 * n33 - n23 * n03;
    const double t1 = n02 * n23 - n22 * n03;
    const double t0 = n02 * n13 - n12 * n03;
    const double c0 = s0 * t5 - s1 * t4 + s2 * t3 + s3 * t2 - s4 * t1 + s5 * t0;
    const double start = pow(3.0 * frob, 0.5); /* Python's (3.0 * frob) ** 0.5 */
    double lam = bound < start ? bound : start; /* Python's min(start, bound), NaN included */
    int converged = 0;
    for (int i = 0; i < 64; ++i) {
        const double l2 = lam * lam;
        const double dp = (4.0 * l2 + 2.0 * c2) * lam + c1;
        if (!(dp > SEPARATION * l2 * lam)) {
            return 0; /* not separated (or NaN) */
        }
        const double step = ((l2 + c2) * l2 + c1 * lam + c0) / dp;
        lam -= step;
        if (fabs(step) <= 1e-12 * lam) {
            converged = 1;
            break;
        }
    }
    if (!converged) {
        return 0;
    }
    const double a11 = n11 - lam;
    const double a22 = n22 - lam;
    const double a33 = n33 - lam;
    const double m01 = n02 * n13 - n12 * n03;
    const double m02 = n02 * n23 - a22 * n03;
    const double m03 = n02 * a33 - n23 * n03;
    const double m12 = n12 * n23 - a22 * n13;
    const double m13 = n12 * a33 - n23 * n13;
    const double m23 = a22 * a33 - n23 * n23;
    const double w = a11 * m23 - n12 * m13 + n13 * m12;
    const double x = -(n01 * m23 - n12 * m03 + n13 * m02);
    const double y = n01 * m13 - a11 * m03 + n13 * m01;
    const double z = -(n01 * m12 - a11 * m02 + n12 * m01);
    const double norm_sq = w * w + x * x + y * y + z * z;
    const double dp = (4.0 * lam * lam + 2.0 * c2) * lam + c1;
    if (!(norm_sq >= 0.25 * dp * dp)) {
        return 0; /* beyond 120 degrees */
    }
    const double s = 1.0 / norm_sq;
    const double ww = w * w * s, xx = x * x * s, yy = y * y * s, zz = z * z * s;
    const double xy = x * y * s, xz = x * z * s, yz = y * z * s;
    const double wx = w * x * s, wy = w * y * s, wz = w * z * s;
    r[0] = ww + xx - yy - zz;
    r[1] = 2.0 * (xy - wz);
    r[2] = 2.0 * (xz + wy);
    r[3] = 2.0 * (xy + wz);
    r[4] = ww - xx + yy - zz;
    r[5] = 2.0 * (yz - wx);
    r[6] = 2.0 * (xz - wy);
    r[7] = 2.0 * (yz + wx);
    r[8] = ww - xx - yy + zz;
    return 1;
}

/* spg.geometry.monitoring.PointTransfer.update on the displacements in plan->y: the rigid fit
 * (cross-covariance H0 + D^T * ref0, the mean displacement) and the points' displacement
 * lengths into plan->fitted; fitted[0] = 0 where Horn's form declines (the caller fits by the
 * SVD instead). */
static void transfer_points(const spg_monitor_plan *plan) {
    const int64_t K = plan->n_targets;
    const int64_t rows = 3 + 2 * plan->n_slots;
    double hm[12] = {0.0};
    for (int64_t a = 0; a < 3; ++a) {
        for (int64_t b = 0; b < 4; ++b) {
            double acc = 0.0;
            for (int64_t k = 0; k < K; ++k) {
                acc += plan->y[k * rows + a] * plan->transfer[4 * k + b];
            }
            hm[4 * a + b] = acc;
        }
    }
    const double h0 = hm[0], h1 = hm[1], h2 = hm[2], h3 = hm[4], h4 = hm[5], h5 = hm[6];
    const double h6 = hm[8], h7 = hm[9], h8 = hm[10];
    const double mean_x = hm[3], mean_y = hm[7], mean_z = hm[11];
    const double *g = plan->cross0;
    const double cross[9] = {h0 + g[0], h1 + g[1], h2 + g[2], h3 + g[3], h4 + g[4],
                             h5 + g[5], h6 + g[6], h7 + g[7], h8 + g[8]};
    const double change =
        (h0 * h0 + h1 * h1 + h2 * h2 + h3 * h3 + h4 * h4 + h5 * h5) + (h6 * h6 + h7 * h7 + h8 * h8);
    double *out = plan->fitted;
    double *r = out + 1;
    out[0] = (double)horn_rotation(cross, g[9] + 2.0 * sqrt(change), r);
    out[10] = mean_x;
    out[11] = mean_y;
    out[12] = mean_z;
    if (out[0] != 1.0) {
        return;
    }
    for (int64_t p = 0; p < plan->n_points; ++p) {
        const double x = plan->points[3 * p], y = plan->points[3 * p + 1];
        const double z = plan->points[3 * p + 2];
        const double vx = mean_x + r[0] * x + r[1] * y + r[2] * z - x;
        const double vy = mean_y + r[3] * x + r[4] * y + r[5] * z - y;
        const double vz = mean_z + r[6] * x + r[7] * y + r[8] * z - z;
        out[13 + p] = sqrt(vx * vx + vy * vy + vz * vz);
    }
}

double spg_monitor_frame(const spg_monitor_plan *plan) {
    if (plan == NULL || plan->n_rays < 1 || plan->n_targets < 1 || plan->n_slots < 1 ||
        plan->n_cameras < 1 || plan->n_points < 0 || plan->n_rays > INT32_MAX ||
        plan->n_targets > INT32_MAX || plan->n_slots > INT32_MAX) {
        return SPG_MONITOR_BAD_PLAN;
    }
    const int64_t R = plan->n_rays;
    for (int64_t r = 0; r < R; ++r) {
        if (!ray_fits(plan, plan->rays + r * RAY_COLUMNS)) {
            return SPG_MONITOR_BAD_RAY;
        }
    }
    /* Every slot before any write: a refused plan leaves every buffer as it was. */
    const int64_t n = plan->n_slots;
    for (int64_t i = 0; i < plan->n_targets * n; ++i) {
        if (plan->slots[i] < 0 || plan->slots[i] > R) {
            return SPG_MONITOR_BAD_SLOT;
        }
    }
    for (int64_t r = 0; r < R; ++r) {
        double *sums = plan->sums + 4 * r;
        centre_ray(plan, plan->rays + r * RAY_COLUMNS, sums);
        const double *geo = plan->geometry + 4 * r;
        double *uv = plan->uv + 2 * r;
        /* Trusted: S0 > 0 and no border weight (as the numpy path's S0 > m3 * 1e30). */
        const double inv = sums[0] > sums[3] * 1e30 ? 1.0 / sums[0] : NAN;
        double u = sums[1] * inv;
        double v = sums[2] * inv;
        u += geo[0];
        v += geo[1];
        uv[0] = u * geo[2];
        uv[1] = v * geo[3];
    }
    plan->uv[2 * R] = 0.0;
    plan->uv[2 * R + 1] = 0.0;

    const int64_t cols = 2 * n;
    const int64_t rows = 3 + cols;
    double largest = 0.0;
    int any_nan = 0;
    for (int64_t k = 0; k < plan->n_targets; ++k) {
        const int64_t *slots = plan->slots + k * n;
        const double *Q = plan->operators + k * rows * cols;
        double *y = plan->y + k * rows;
        for (int64_t i = 0; i < rows; ++i) {
            const double *q = Q + i * cols;
            double acc = 0.0;
            for (int64_t s = 0; s < n; ++s) {
                const double *x = plan->uv + 2 * slots[s];
                acc += q[2 * s] * x[0];
                acc += q[2 * s + 1] * x[1];
            }
            y[i] = acc;
        }
        const double d2 = y[0] * y[0] + y[1] * y[1] + y[2] * y[2];
        plan->distance_sq[k] = d2;
        if (isnan(d2)) {
            any_nan = 1;
        } else if (d2 > largest) {
            largest = d2;
        }
    }
    if (plan->n_points > 0) {
        transfer_points(plan);
    }
    return any_nan ? NAN : largest;
}
