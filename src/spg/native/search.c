/* The full-image search in one pass (spg/imaging/_runs_native.py binds it; spg/imaging/runs.py is
 * the numpy reference it must equal).
 *
 * Row by row, the kernel thresholds the grey image, cuts each row's target pixels into runs
 * (maximal horizontal stretches), joins every run to the runs of the row above that reach within
 * one column of it (8-connectivity) by union-find, and adds up each run's §4.3.1 centring sums
 * into its component: area, Σw, Σw·column, Σw·row with w = g − t (t − g for dark targets), the
 * plain Σcolumn and Σrow, the bounding block and the peak grey value.  All sums are of whole
 * numbers in int64, so they are exact and equal to the numpy path's.
 *
 * Labels are handed out in the order the scan meets runs that touch nothing above; a component's
 * first pixel in raster order starts such a run, so the smallest label of a component is its
 * scan-order number, and joining always keeps the smaller label as the root.  At the end the
 * roots are compacted in label order: the components come out in scan order (§4.3.1).
 *
 * Dark targets are bright ones of the inverted image: g ≤ t  ⟺  255 − g ≥ 255 − t, with the same
 * weight t − g = (255 − g) − (255 − t) and the peak 255 − max(255 − g).
 *
 * Every pixel is judged target or background once: a pixel that another thread changes while
 * the kernel runs gives a wrong (torn) result for that frame, never a run of no pixels or two
 * runs without a gap, which would write past the scratch for runs.
 *
 * Memory: nothing is allocated.  The caller passes the scratch for two rows of runs, the
 * union-find parents and the per-label table (capacity labels); more labels than that is
 * reported (with the count needed) and nothing is written past any buffer.
 */

#include <stddef.h>
#include <stdint.h>

/* The columns of a row of the per-label table (the caller's (capacity, SPG_SEARCH_COLUMNS) int64). */
enum {
    COL_LEFT,   /* leftmost column */
    COL_TOP,    /* top row */
    COL_RIGHT,  /* rightmost column; the width on output */
    COL_BOTTOM, /* bottom row; the height on output */
    COL_AREA,   /* pixels */
    COL_SW,     /* Σw */
    COL_SWX,    /* Σw·column */
    COL_SWY,    /* Σw·row */
    COL_PX,     /* Σcolumn */
    COL_PY,     /* Σrow */
    COL_PEAK,   /* max of the (possibly inverted) grey value; the peak grey value on output */
    SPG_SEARCH_COLUMNS
};

/* Return codes below zero. */
#define SPG_SEARCH_OVERFLOW (-1) /* more labels than capacity; *needed says how many */
#define SPG_SEARCH_BAD_ARGS (-2) /* a size, stride or buffer length is impossible */

/* Image limits that keep every sum exact in int64: Σw·column ≤ 255 · pixels · side < 2⁶³. */
#define MAX_SIDE ((int64_t)1 << 20)
#define MAX_PIXELS ((int64_t)1 << 34)

/* Block coordinates whose sums of two stay inside int64. */
#define MAX_BOX ((int64_t)1 << 61)

/* Background is skipped this many bytes at a time (a max reduction the compiler vectorises). */
#define SKIP 32

int spg_search_columns(void) { return SPG_SEARCH_COLUMNS; }

/* Scratch int32 entries needed for rows of `width` pixels: start, end and label of up to
 * ⌈width / 2⌉ runs, for two rows. */
int64_t spg_search_scratch(int64_t width) { return width > 0 ? 6 * ((width + 1) / 2) : 0; }

static int32_t find_root(int32_t *parent, int32_t a) {
    while (parent[a] != a) {
        parent[a] = parent[parent[a]]; /* path halving */
        a = parent[a];
    }
    return a;
}

static int64_t min64(int64_t a, int64_t b) { return a < b ? a : b; }
static int64_t max64(int64_t a, int64_t b) { return a > b ? a : b; }

/* Join root b under root a (a < b): its sums go to a. */
static void join(int32_t *parent, int64_t *table, int32_t a, int32_t b) {
    int64_t *ra = table + (ptrdiff_t)a * SPG_SEARCH_COLUMNS;
    const int64_t *rb = table + (ptrdiff_t)b * SPG_SEARCH_COLUMNS;
    parent[b] = a;
    ra[COL_LEFT] = min64(ra[COL_LEFT], rb[COL_LEFT]);
    ra[COL_TOP] = min64(ra[COL_TOP], rb[COL_TOP]);
    ra[COL_RIGHT] = max64(ra[COL_RIGHT], rb[COL_RIGHT]);
    ra[COL_BOTTOM] = max64(ra[COL_BOTTOM], rb[COL_BOTTOM]);
    for (int c = COL_AREA; c <= COL_PY; c++) ra[c] += rb[c];
    ra[COL_PEAK] = max64(ra[COL_PEAK], rb[COL_PEAK]);
}

/* Position of the first pixel at or after x (< width) whose value ^ flip is ≥ t, or width. */
static int64_t next_target(const uint8_t *row, int64_t x, int64_t width, uint8_t flip, uint8_t t) {
    while (x + SKIP <= width) {
        uint8_t most = 0;
        for (int k = 0; k < SKIP; k++) {
            uint8_t v = (uint8_t)(row[x + k] ^ flip);
            most = v > most ? v : most;
        }
        if (most >= t) break;
        x += SKIP;
    }
    while (x < width && (uint8_t)(row[x] ^ flip) < t) x++;
    return x;
}

/* Label the 8-connected components of {g ≥ t} (bright) or {g ≤ t} (dark) of a grey image.
 *
 * grey      (height, width) uint8, row r at grey + r · stride (stride ≥ width)
 * threshold t, 0..255;  dark: 0 bright targets, 1 dark targets
 * scratch   int32 × scratch_len, scratch_len ≥ spg_search_scratch(width)
 * parent    int32 × capacity;  table  int64 × capacity × SPG_SEARCH_COLUMNS
 * needed    out: the labels this image needs (written on success and on overflow)
 *
 * Returns the number of components K ≥ 0, their rows 0..K−1 of table in scan order
 * (left, top, width, height, area, Σw, Σw·column, Σw·row, Σcolumn, Σrow, peak); or
 * SPG_SEARCH_OVERFLOW (table contents undefined, *needed set) or SPG_SEARCH_BAD_ARGS. */
int64_t spg_search_label(const uint8_t *grey, int64_t height, int64_t width, int64_t stride,
                         int threshold, int dark, int32_t *scratch, int64_t scratch_len,
                         int32_t *parent, int64_t *table, int64_t capacity, int64_t *needed) {
    if (grey == NULL || scratch == NULL || needed == NULL || height <= 0 || width <= 0 ||
        width > MAX_SIDE || height > MAX_SIDE || width * height > MAX_PIXELS || stride < width ||
        threshold < 0 || threshold > 255 ||
        scratch_len < spg_search_scratch(width) || capacity < 0 || capacity > INT32_MAX ||
        (capacity > 0 && (parent == NULL || table == NULL)))
        return SPG_SEARCH_BAD_ARGS;
    const uint8_t flip = dark ? 0xFF : 0x00;
    const uint8_t t = (uint8_t)(dark ? 255 - threshold : threshold);
    const int64_t per_row = (width + 1) / 2;
    int32_t *prev_s = scratch, *prev_e = scratch + per_row, *prev_l = scratch + 2 * per_row;
    int32_t *cur_s = scratch + 3 * per_row, *cur_e = scratch + 4 * per_row;
    int32_t *cur_l = scratch + 5 * per_row;
    int64_t n_prev = 0, labels = 0;
    int overflow = 0;

    for (int64_t y = 0; y < height; y++) {
        const uint8_t *row = grey + y * stride;
        int64_t n_cur = 0, j = 0, x = 0;
        for (;;) {
            x = next_target(row, x, width, flip, t);
            if (x >= width) break;
            const int64_t x0 = x;
            int64_t sum_v = 0, sum_vx = 0;
            uint8_t most = 0;
            while (x < width) {
                const uint8_t v = (uint8_t)(row[x] ^ flip);
                if (v < t) break;
                sum_v += v;
                sum_vx += (int64_t)v * x;
                most = v > most ? v : most;
                x++;
            }
            if (x == x0) {
                /* The pixel next_target found is background now: another thread is writing the
                 * image.  Skip it, so that every run keeps at least one pixel. */
                x++;
                continue;
            }
            const int64_t x1 = x - 1, len = x - x0;
            /* Runs above touching [x0, x1] within one column: from the first ending at or after
             * x0 − 1, while they start at or before x1 + 1.  The first of them may touch the next
             * run too, so j stays on it. */
            while (j < n_prev && prev_e[j] < x0 - 1) j++;
            int32_t label = -1;
            for (int64_t k = j; k < n_prev && prev_s[k] <= x1 + 1; k++) {
                if (overflow) {
                    label = 0; /* touches something: no new label; nothing is written */
                    break;
                }
                const int32_t r = find_root(parent, prev_l[k]);
                if (label < 0) {
                    label = r;
                } else if (r != label) {
                    const int32_t lo = r < label ? r : label, hi = r < label ? label : r;
                    join(parent, table, lo, hi);
                    label = lo;
                }
            }
            if (label < 0) {
                if (labels >= capacity) overflow = 1;
                labels++;
                if (!overflow) {
                    label = (int32_t)(labels - 1);
                    parent[label] = label;
                    int64_t *e = table + (ptrdiff_t)label * SPG_SEARCH_COLUMNS;
                    e[COL_LEFT] = x0;
                    e[COL_TOP] = y;
                    e[COL_RIGHT] = x1;
                    e[COL_BOTTOM] = y;
                    for (int c = COL_AREA; c < SPG_SEARCH_COLUMNS; c++) e[c] = 0;
                }
            }
            if (!overflow) {
                int64_t *e = table + (ptrdiff_t)label * SPG_SEARCH_COLUMNS;
                const int64_t sum_x = (x0 + x1) * len / 2;
                const int64_t w = sum_v - (int64_t)t * len;
                e[COL_LEFT] = min64(e[COL_LEFT], x0);
                e[COL_RIGHT] = max64(e[COL_RIGHT], x1);
                e[COL_BOTTOM] = max64(e[COL_BOTTOM], y);
                e[COL_AREA] += len;
                e[COL_SW] += w;
                e[COL_SWX] += sum_vx - (int64_t)t * sum_x;
                e[COL_SWY] += w * y;
                e[COL_PX] += sum_x;
                e[COL_PY] += len * y;
                e[COL_PEAK] = max64(e[COL_PEAK], most);
            }
            cur_s[n_cur] = (int32_t)x0;
            cur_e[n_cur] = (int32_t)x1;
            cur_l[n_cur] = label;
            n_cur++; /* runs are ≥ 1 pixel with a gap between: at most per_row of them */
            x++;     /* row[x] was read as background (or x = width): the gap, never re-read */
        }
        int32_t *swap;
        swap = prev_s, prev_s = cur_s, cur_s = swap;
        swap = prev_e, prev_e = cur_e, cur_e = swap;
        swap = prev_l, prev_l = cur_l, cur_l = swap;
        n_prev = n_cur;
    }
    *needed = labels;
    if (overflow) return SPG_SEARCH_OVERFLOW;
    /* Roots in label order are the components in scan order; k ≤ l, so in place is safe. */
    int64_t k = 0;
    for (int64_t l = 0; l < labels; l++) {
        if (parent[l] != l) continue;
        int64_t *out = table + k * SPG_SEARCH_COLUMNS;
        const int64_t *in = table + l * SPG_SEARCH_COLUMNS;
        for (int c = 0; c < SPG_SEARCH_COLUMNS; c++) out[c] = in[c];
        out[COL_RIGHT] = in[COL_RIGHT] - in[COL_LEFT] + 1;
        out[COL_BOTTOM] = in[COL_BOTTOM] - in[COL_TOP] + 1;
        out[COL_PEAK] = dark ? 255 - in[COL_PEAK] : in[COL_PEAK];
        k++;
    }
    return k;
}

/* The pairs of blocks (left, top, width, height) that overlap or touch, for blocks in scan order
 * (tops non-decreasing, as spg_search_label gives them): the same pairs as the numpy
 * spg.imaging._pairs.touching_pairs, each as (i, j) with left[i] ≤ left[j] and both ways round
 * where the lefts are equal.  A sweep down the tops: block j can touch block i < j only while
 * top[j] ≤ top[i] + height[i], so the work is the pairs of blocks sharing a band of rows.
 *
 * boxes (count, 4) int64;  out_i, out_j int64 × capacity;  needed out: the pairs found.
 * Returns the number of pairs, SPG_SEARCH_OVERFLOW (more than capacity; *needed set, nothing
 * written past capacity) or SPG_SEARCH_BAD_ARGS (also for tops out of order, and for a value
 * beyond ±MAX_BOX, where left + width or top + height could overflow). */
int64_t spg_search_touching(const int64_t *boxes, int64_t count, int64_t *out_i, int64_t *out_j,
                            int64_t capacity, int64_t *needed) {
    if (count < 0 || count > INT64_MAX / 4 || capacity < 0 || needed == NULL ||
        (count > 0 && boxes == NULL) ||
        (capacity > 0 && (out_i == NULL || out_j == NULL)))
        return SPG_SEARCH_BAD_ARGS;
    for (int64_t i = 0; i < 4 * count; i++)
        if (boxes[i] > MAX_BOX || boxes[i] < -MAX_BOX) return SPG_SEARCH_BAD_ARGS;
    for (int64_t i = 1; i < count; i++)
        if (boxes[4 * i + 1] < boxes[4 * (i - 1) + 1]) return SPG_SEARCH_BAD_ARGS;
    int64_t n = 0;
    for (int64_t i = 0; i < count; i++) {
        const int64_t *a = boxes + 4 * i;
        for (int64_t j = i + 1; j < count; j++) {
            const int64_t *b = boxes + 4 * j;
            if (b[1] > a[1] + a[3]) break;
            if (b[0] > a[0] + a[2] || a[0] > b[0] + b[2]) continue;
            if (a[0] <= b[0]) {
                if (n < capacity) out_i[n] = i, out_j[n] = j;
                n++;
            }
            if (b[0] <= a[0]) {
                if (n < capacity) out_i[n] = j, out_j[n] = i;
                n++;
            }
        }
    }
    *needed = n;
    return n > capacity ? SPG_SEARCH_OVERFLOW : n;
}
