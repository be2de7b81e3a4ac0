/* The trainer's split search, compiled: per node and candidate split, the sum of the residuals
 * of the node's samples that go left, and how many they are.
 *
 * Why not one BLAS product of go-left masks with the residuals (the earlier design): the masks
 * are small, so multi-threaded BLAS spends its time synchronising, and its spinning threads
 * stall whenever another process takes a core (measured 3.5-9x slower with one busy process on
 * one of two cores).  Here the work is cut into small units that the project's own threads take
 * from a shared counter: a thread whose core is taken simply takes fewer units, and no thread
 * spins.
 *
 * Two passes, each over units taken from a counter.  First every sample's go-left indicator of
 * each candidate of its node, as 0.0/1.0 (units: blocks of samples).  Then the sums (units: one
 * node x one slice of WIDTH coordinates, all the node's candidates): a register tile of
 * TILE_C candidates x TILE_V vectors runs over a block of KC samples, as a matrix product's
 * kernel does, so it is about as fast as BLAS on one core.
 *
 * The bits do not depend on the thread count or on scheduling: every sum is one float32
 * accumulation, by one thread, over the node's samples in increasing sample order,
 * sum += r * g with g 0.0 or 1.0.  r * 1.0 is r, and adding r * 0.0 (a zero) leaves a sum as it
 * is (a sum that starts at +0.0 never becomes -0.0), so each sum is the plain ordered sum of the
 * left samples' residuals (finite numbers), which the trainer's numpy twin computes too.
 *
 * split_sums(feat, order, starts, i1, i2, th, resid, sums, counts, threads)
 *     feat uint8 (S, P) feature-pool pixels; order intp (S,) the samples grouped by node, in
 *     increasing order within a node; starts intp (nodes + 1,) where each node's samples begin
 *     in order; i1, i2 intp and th float32 (nodes, k) the candidates; resid float32 (S, D).
 *     Writes sums float32 (nodes, k + 1, D): column j < k the left sum of candidate j
 *     (pixel[i1] - pixel[i2] > th), column k the node's whole sum; counts int64 (nodes, k + 1)
 *     the matching sample counts.  threads >= 1.  MemoryError when scratch memory is short.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <pthread.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

/* a vector of 8 floats at any float's address (GCC / Clang vector extension) */
typedef float vf __attribute__((vector_size(32), aligned(4), may_alias));
#define VEC 8              /* floats per vector */
#define TILE_V 3           /* vectors of coordinates per register tile */
#define TILE_C 4           /* candidates per register tile */
#define WIDTH (TILE_V * VEC) /* coordinates per unit */
#define KC 128             /* samples per block: the block's residual slice stays in cache */
#define ROWS 256           /* samples per unit of the indicator pass */
#define MAX_THREADS 64
/* Below this much work a pass runs on the calling thread alone: waking a helper, and waiting
 * for it when its core is taken, costs more than it saves. */
#define MIN_PARALLEL_INDICATORS (1 << 16) /* samples x candidates */
#define MIN_PARALLEL_SUMS (1 << 22)       /* samples x candidates x coordinates */

/* An AVX2 + FMA copy of the sum kernel beside the baseline one, picked at load time (x86-64,
 * GCC 11+); elsewhere the compiler's default vectorisation.  Same bits either way: a fused
 * multiply-add by 1.0 or 0.0 rounds as the separate multiply and add do. */
#if defined(__x86_64__) && defined(__GNUC__) && !defined(__clang__) && __GNUC__ >= 11
#define KERNEL_CLONES __attribute__((target_clones("arch=x86-64-v3", "default")))
#else
#define KERNEL_CLONES
#endif

typedef struct {
    const uint8_t *feat;
    const Py_ssize_t *order, *starts, *i1, *i2;
    const float *th, *resid;
    float *go; /* (S, cols) indicators, in the order of `order` */
    float *sums;
    int64_t *counts;
    Py_ssize_t samples, nodes, pool, dim, cols, slices;
    Py_ssize_t units, next, done; /* the current pass: its units, the next to take, finished */
    int pass;                     /* 0: indicators, 1: sums */
} Job;

/* Indicator unit: samples [ROWS * unit, ...) of `order`, whichever nodes they belong to. */
static void indicator_unit(const Job *job, Py_ssize_t unit) {
    const Py_ssize_t first = unit * ROWS, k = job->cols - 1;
    const Py_ssize_t last = first + ROWS < job->samples ? first + ROWS : job->samples;
    Py_ssize_t n = 0, lo = 0, hi = job->nodes; /* the node of position `first` */
    while (lo < hi) {
        const Py_ssize_t mid = (lo + hi) / 2;
        if (job->starts[mid + 1] <= first) lo = mid + 1; else hi = mid;
    }
    n = lo;
    for (Py_ssize_t s = first; s < last; ++s) {
        while (job->starts[n + 1] <= s)
            ++n;
        const Py_ssize_t *a = job->i1 + n * k, *b = job->i2 + n * k;
        const float *t = job->th + n * k;
        const uint8_t *f = job->feat + job->order[s] * job->pool;
        float *g = job->go + s * job->cols;
        for (Py_ssize_t j = 0; j < k; ++j)
            g[j] = (float)((float)((int)f[a[j]] - (int)f[b[j]]) > t[j]);
        g[k] = 1.0f;
    }
}

/* acc (the tile: candidates c0 .. c0 + nc, NV vectors at r) += r * g over samples [s0, s1). */
#define TILE_KERNEL(NV)                                                                        \
    for (Py_ssize_t c0 = 0; c0 < cols; c0 += TILE_C) {                                         \
        const Py_ssize_t nc = cols - c0 < TILE_C ? cols - c0 : TILE_C;                         \
        vf acc[TILE_C][NV];                                                                    \
        for (int c = 0; c < TILE_C; ++c)                                                       \
            for (int v = 0; v < NV; ++v)                                                       \
                acc[c][v] = c < nc ? *(const vf *)(part + (c0 + c) * WIDTH + v * VEC)          \
                                   : (vf){0};                                                  \
        for (Py_ssize_t s = s0; s < s1; ++s) {                                                 \
            const float *r = job->resid + job->order[s] * dim + d0;                            \
            const float *g = job->go + s * cols + c0;                                          \
            vf x[NV];                                                                          \
            for (int v = 0; v < NV; ++v)                                                       \
                x[v] = *(const vf *)(r + v * VEC);                                             \
            for (int c = 0; c < TILE_C; ++c) {                                                 \
                const float gc = c < nc ? g[c] : 0.0f;                                         \
                for (int v = 0; v < NV; ++v)                                                   \
                    acc[c][v] += x[v] * gc;                                                    \
            }                                                                                  \
        }                                                                                      \
        for (int c = 0; c < TILE_C; ++c)                                                       \
            if (c < nc)                                                                        \
                for (int v = 0; v < NV; ++v)                                                   \
                    *(vf *)(part + (c0 + c) * WIDTH + v * VEC) = acc[c][v];                    \
    }

/* Sum unit: node n, coordinates [d0, d0 + w) of all the node's columns; part (cols, WIDTH)
 * holds the running sums between sample blocks.  The slice at d0 = 0 also counts. */
KERNEL_CLONES
static void sum_unit(const Job *job, Py_ssize_t unit, float *part) {
    const Py_ssize_t n = unit / job->slices, d0 = (unit % job->slices) * WIDTH;
    const Py_ssize_t dim = job->dim, cols = job->cols;
    const Py_ssize_t w = dim - d0 < WIDTH ? dim - d0 : WIDTH;
    const Py_ssize_t first = job->starts[n], end = job->starts[n + 1];
    memset(part, 0, (size_t)cols * WIDTH * sizeof(float));
    for (Py_ssize_t s0 = first; s0 < end; s0 += KC) {
        const Py_ssize_t s1 = end - s0 < KC ? end : s0 + KC;
        if (w == WIDTH) {
            TILE_KERNEL(TILE_V)
        } else {
            for (Py_ssize_t s = s0; s < s1; ++s) { /* the last, narrower slice */
                const float *r = job->resid + job->order[s] * dim + d0;
                const float *g = job->go + s * cols;
                for (Py_ssize_t c = 0; c < cols; ++c)
                    for (Py_ssize_t d = 0; d < w; ++d)
                        part[c * WIDTH + d] += r[d] * g[c];
            }
        }
    }
    float *out = job->sums + n * cols * dim + d0;
    for (Py_ssize_t c = 0; c < cols; ++c)
        memcpy(out + c * dim, part + c * WIDTH, (size_t)w * sizeof(float));
    if (d0 == 0) {
        int64_t *cnt = job->counts + n * cols;
        for (Py_ssize_t c = 0; c < cols; ++c)
            cnt[c] = 0;
        for (Py_ssize_t s = first; s < end; ++s)
            for (Py_ssize_t c = 0; c < cols; ++c)
                cnt[c] += job->go[s * cols + c] != 0.0f;
    }
}

/* Take units of the job's pass until none is left. */
static void take_units(Job *job) {
    float *part = NULL;
    if (job->pass == 1 && (part = malloc((size_t)job->cols * WIDTH * sizeof(float))) == NULL)
        return; /* the other threads take the units */
    for (;;) {
        const Py_ssize_t unit = __atomic_fetch_add(&job->next, 1, __ATOMIC_RELAXED);
        if (unit >= job->units)
            break;
        if (job->pass == 0)
            indicator_unit(job, unit);
        else
            sum_unit(job, unit, part);
        __atomic_fetch_add(&job->done, 1, __ATOMIC_RELEASE);
    }
    free(part);
}

/* The helper threads: started once, they sleep on a condition variable between passes (never
 * spin).  The caller posts a pass, takes units itself, and waits only for the units that
 * helpers are working on: a helper that wakes late (its core taken) finds the pass gone and
 * sleeps again, so it never holds the caller up. */
static struct {
    pthread_mutex_t lock;          /* guards everything below */
    pthread_cond_t wake, idle;
    pthread_mutex_t in_use;        /* one caller at a time; others work alone */
    Job *job;                      /* the posted pass, or NULL */
    unsigned long generation;      /* bumped at every posted pass */
    int helpers, active, limit;    /* threads started; helpers inside the pass; its limit */
} pool = {PTHREAD_MUTEX_INITIALIZER, PTHREAD_COND_INITIALIZER, PTHREAD_COND_INITIALIZER,
          PTHREAD_MUTEX_INITIALIZER, NULL, 0, 0, 0, 0};

/* A forked child has none of the helpers: start from an empty pool. */
static void pool_after_fork(void) {
    pthread_mutex_init(&pool.lock, NULL);
    pthread_cond_init(&pool.wake, NULL);
    pthread_cond_init(&pool.idle, NULL);
    pthread_mutex_init(&pool.in_use, NULL);
    pool.job = NULL;
    pool.helpers = pool.active = pool.limit = 0;
}

static void *helper(void *arg) {
    (void)arg;
    unsigned long seen = 0;
    pthread_mutex_lock(&pool.lock);
    for (;;) {
        while (pool.generation == seen)
            pthread_cond_wait(&pool.wake, &pool.lock);
        seen = pool.generation;
        Job *job = pool.job;
        if (job == NULL || pool.active >= pool.limit)
            continue; /* the pass ended before this thread woke, or has its threads */
        ++pool.active;
        pthread_mutex_unlock(&pool.lock);
        take_units(job);
        pthread_mutex_lock(&pool.lock);
        if (--pool.active == 0)
            pthread_cond_signal(&pool.idle);
    }
    return NULL;
}

/* Run one pass of `units` units on up to `threads` threads (the caller's included, alone for
 * little work); nonzero when a unit was left undone (scratch memory ran out). */
static int run_pass(Job *job, int pass, Py_ssize_t units, int threads) {
    job->pass = pass;
    job->units = units;
    job->next = job->done = 0;
    const int want = threads < MAX_THREADS ? threads - 1 : MAX_THREADS - 1;
    const double work = (double)job->samples * (double)job->cols * (pass ? (double)job->dim : 1.0);
    const double least = pass ? MIN_PARALLEL_SUMS : MIN_PARALLEL_INDICATORS;
    if (want < 1 || units < 2 || work < least || pthread_mutex_trylock(&pool.in_use) != 0) {
        take_units(job); /* one thread, or another caller holds the helpers */
        return __atomic_load_n(&job->done, __ATOMIC_ACQUIRE) < units;
    }
    pthread_mutex_lock(&pool.lock);
    while (pool.helpers < want) {
        pthread_t t;
        if (pthread_create(&t, NULL, helper, NULL) != 0)
            break; /* fewer helpers: the others take the units */
        pthread_detach(t);
        ++pool.helpers;
    }
    pool.job = job;
    pool.limit = want;
    ++pool.generation;
    pthread_cond_broadcast(&pool.wake);
    pthread_mutex_unlock(&pool.lock);
    take_units(job);
    pthread_mutex_lock(&pool.lock);
    pool.job = NULL; /* late helpers skip this pass */
    while (pool.active > 0)
        pthread_cond_wait(&pool.idle, &pool.lock);
    pthread_mutex_unlock(&pool.lock);
    pthread_mutex_unlock(&pool.in_use);
    return __atomic_load_n(&job->done, __ATOMIC_ACQUIRE) < units;
}

static PyObject *split_sums(PyObject *self, PyObject *args) {
    Py_buffer feat, order, starts, i1, i2, th, resid, sums, counts;
    int threads;
    if (!PyArg_ParseTuple(args, "y*y*y*y*y*y*y*w*w*i", &feat, &order, &starts, &i1, &i2, &th,
                          &resid, &sums, &counts, &threads))
        return NULL;
    Job job = {
        .feat = (const uint8_t *)feat.buf, .order = (const Py_ssize_t *)order.buf,
        .starts = (const Py_ssize_t *)starts.buf, .i1 = (const Py_ssize_t *)i1.buf,
        .i2 = (const Py_ssize_t *)i2.buf, .th = (const float *)th.buf,
        .resid = (const float *)resid.buf, .sums = (float *)sums.buf,
        .counts = (int64_t *)counts.buf,
    };
    job.samples = order.len / (Py_ssize_t)sizeof(Py_ssize_t);
    job.nodes = starts.len / (Py_ssize_t)sizeof(Py_ssize_t) - 1;
    job.cols = job.nodes > 0 ? counts.len / (Py_ssize_t)sizeof(int64_t) / job.nodes : 1;
    job.pool = job.samples ? feat.len / job.samples : 0;
    job.dim = job.nodes > 0 ? sums.len / (Py_ssize_t)sizeof(float) / (job.nodes * job.cols) : 0;
    job.slices = job.dim > 0 ? (job.dim + WIDTH - 1) / WIDTH : 1;
    job.go = malloc((size_t)(job.samples > 0 ? job.samples : 1) * (size_t)job.cols
                    * sizeof(float));
    int failed = job.go == NULL;
    if (!failed) {
        Py_BEGIN_ALLOW_THREADS
        memset(job.sums, 0, (size_t)sums.len);
        failed = run_pass(&job, 0, (job.samples + ROWS - 1) / ROWS, threads)
                 || run_pass(&job, 1, job.nodes * job.slices, threads);
        Py_END_ALLOW_THREADS
    }
    free(job.go);
    PyBuffer_Release(&feat); PyBuffer_Release(&order); PyBuffer_Release(&starts);
    PyBuffer_Release(&i1); PyBuffer_Release(&i2); PyBuffer_Release(&th);
    PyBuffer_Release(&resid); PyBuffer_Release(&sums); PyBuffer_Release(&counts);
    if (failed)
        return PyErr_NoMemory();
    Py_RETURN_NONE;
}

/* Group the samples by node (a stable counting sort): order and starts as split_sums takes
 * them.  counts: scratch of nodes + 1. */
static void group_by_node(const Py_ssize_t *node_of, Py_ssize_t samples, Py_ssize_t nodes,
                          Py_ssize_t *order, Py_ssize_t *starts, Py_ssize_t *fill) {
    memset(starts, 0, (size_t)(nodes + 1) * sizeof(Py_ssize_t));
    for (Py_ssize_t s = 0; s < samples; ++s)
        ++starts[node_of[s] + 1];
    for (Py_ssize_t n = 0; n < nodes; ++n)
        starts[n + 1] += starts[n];
    memcpy(fill, starts, (size_t)nodes * sizeof(Py_ssize_t));
    for (Py_ssize_t s = 0; s < samples; ++s)
        order[fill[node_of[s]]++] = s;
}

/* The best candidate of node n (the first of the highest scores, as numpy's argmax):
 * score = |L|^2 / nL + |R|^2 / nR in double, each square sum added in coordinate order, R the
 * node's sum less L; -1 when a side is empty. */
static Py_ssize_t best_split(const float *sums, const int64_t *counts, Py_ssize_t k,
                             Py_ssize_t dim) {
    const float *node = sums + k * dim;
    const double n_all = (double)counts[k];
    Py_ssize_t best = 0;
    double best_score = 0.0;
    for (Py_ssize_t j = 0; j < k; ++j) {
        const double nl = (double)counts[j], nr = n_all - nl;
        double score = -1.0;
        if (counts[j] > 0 && counts[k] - counts[j] > 0) {
            double sl = 0.0, sr = 0.0;
            for (Py_ssize_t d = 0; d < dim; ++d) {
                const double l = (double)sums[j * dim + d];
                const double r = (double)node[d] - l;
                sl += l * l;
                sr += r * r;
            }
            score = sl / nl + sr / nr;
        }
        if (j == 0 || score > best_score) {
            best = j;
            best_score = score;
        }
    }
    return best;
}

/* grow_tree(feat, resid, i1, i2, th, depth, threads, nu, best, leaf_of, leaf_sums,
 *           leaf_counts, leaves)
 *
 * One tree, breadth first: at each level the split sums of every node (as split_sums), the
 * best candidate per node (best_split), and the samples moved to the children.  i1, i2 intp
 * and th float32 (2^depth - 1, k): the candidates of every node in breadth-first order.
 * Writes best int64 (2^depth - 1,) the chosen candidate per node, leaf_of intp (S,) each
 * sample's leaf, leaf_sums float64 (2^depth, D) and leaf_counts int64 (2^depth,): each leaf's
 * residual sum (the chosen split's left sum, and the node's sum less it) and sample count.
 * With nu >= 0 (every sample has every coordinate) also the leaves, float32 (2^depth, D)
 * nu * sum / count in double (0 for an empty leaf), subtracted from each sample's residual:
 * the whole tree in one call.  The trainer's numpy path computes the same bits. */
static PyObject *grow_tree(PyObject *self, PyObject *args) {
    Py_buffer feat, resid, i1, i2, th, best, leaf_of, leaf_sums, leaf_counts, leaves;
    int depth, threads;
    double nu;
    if (!PyArg_ParseTuple(args, "y*w*y*y*y*iidw*w*w*w*w*", &feat, &resid, &i1, &i2, &th, &depth,
                          &threads, &nu, &best, &leaf_of, &leaf_sums, &leaf_counts, &leaves))
        return NULL;
    const Py_ssize_t samples = leaf_of.len / (Py_ssize_t)sizeof(Py_ssize_t);
    const Py_ssize_t splits = ((Py_ssize_t)1 << depth) - 1, half = (Py_ssize_t)1 << (depth - 1);
    const Py_ssize_t k = th.len / (Py_ssize_t)sizeof(float) / splits, cols = k + 1;
    const Py_ssize_t dim = samples ? resid.len / (Py_ssize_t)sizeof(float) / samples : 0;
    Job job = {
        .feat = (const uint8_t *)feat.buf, .resid = (const float *)resid.buf,
        .samples = samples, .pool = samples ? feat.len / samples : 0, .dim = dim,
        .cols = cols, .slices = dim > 0 ? (dim + WIDTH - 1) / WIDTH : 1,
    };
    Py_ssize_t *node_of = (Py_ssize_t *)leaf_of.buf;
    Py_ssize_t *order = malloc((size_t)(samples + 1) * sizeof(Py_ssize_t));
    Py_ssize_t *starts = malloc((size_t)(half + 1) * sizeof(Py_ssize_t));
    Py_ssize_t *fill = malloc((size_t)(half + 1) * sizeof(Py_ssize_t));
    float *sums = malloc((size_t)half * (size_t)cols * (size_t)(dim > 0 ? dim : 1) * sizeof(float));
    int64_t *counts = malloc((size_t)half * (size_t)cols * sizeof(int64_t));
    job.go = malloc((size_t)(samples > 0 ? samples : 1) * (size_t)cols * sizeof(float));
    int failed = !order || !starts || !fill || !sums || !counts || !job.go;
    if (!failed) {
        Py_BEGIN_ALLOW_THREADS
        int64_t *chosen = (int64_t *)best.buf;
        double *lsum = (double *)leaf_sums.buf;
        int64_t *lcount = (int64_t *)leaf_counts.buf;
        memset(node_of, 0, (size_t)samples * sizeof(Py_ssize_t));
        for (int level = 0; level < depth && !failed; ++level) {
            const Py_ssize_t nodes = (Py_ssize_t)1 << level, first = nodes - 1;
            group_by_node(node_of, samples, nodes, order, starts, fill);
            job.order = order;
            job.starts = starts;
            job.nodes = nodes;
            job.i1 = (const Py_ssize_t *)i1.buf + first * k;
            job.i2 = (const Py_ssize_t *)i2.buf + first * k;
            job.th = (const float *)th.buf + first * k;
            job.sums = sums;
            job.counts = counts;
            memset(sums, 0, (size_t)nodes * (size_t)cols * (size_t)dim * sizeof(float));
            failed = run_pass(&job, 0, (samples + ROWS - 1) / ROWS, threads)
                     || run_pass(&job, 1, nodes * job.slices, threads);
            for (Py_ssize_t n = 0; n < nodes && !failed; ++n)
                chosen[first + n] = best_split(sums + n * cols * dim, counts + n * cols, k, dim);
            for (Py_ssize_t s = 0; s < samples && !failed; ++s) {
                const Py_ssize_t n = node_of[s], c = first + n, j = chosen[c];
                const uint8_t *f = job.feat + s * job.pool;
                const Py_ssize_t a = ((const Py_ssize_t *)i1.buf)[c * k + j];
                const Py_ssize_t b = ((const Py_ssize_t *)i2.buf)[c * k + j];
                const int left = (float)((int)f[a] - (int)f[b]) > ((const float *)th.buf)[c * k + j];
                node_of[s] = 2 * n + (left ? 0 : 1);
            }
            if (level == depth - 1 && !failed) {
                for (Py_ssize_t n = 0; n < nodes; ++n) {
                    const Py_ssize_t j = chosen[first + n];
                    const float *l = sums + (n * cols + j) * dim, *all = sums + (n * cols + k) * dim;
                    for (Py_ssize_t d = 0; d < dim; ++d) {
                        lsum[(2 * n) * dim + d] = (double)l[d];
                        lsum[(2 * n + 1) * dim + d] = (double)all[d] - (double)l[d];
                    }
                    lcount[2 * n] = counts[n * cols + j];
                    lcount[2 * n + 1] = counts[n * cols + k] - counts[n * cols + j];
                }
            }
        }
        if (nu >= 0 && !failed) {
            float *lv = (float *)leaves.buf, *r = (float *)resid.buf;
            for (Py_ssize_t l = 0; l < 2 * half; ++l)
                for (Py_ssize_t d = 0; d < dim; ++d)
                    lv[l * dim + d] = lcount[l] > 0
                        ? (float)(nu * lsum[l * dim + d] / (double)lcount[l]) : 0.0f;
            for (Py_ssize_t s = 0; s < samples; ++s) {
                const float *restrict step = lv + node_of[s] * dim;
                float *restrict rs = r + s * dim;
                for (Py_ssize_t d = 0; d < dim; ++d)
                    rs[d] -= step[d];
            }
        }
        Py_END_ALLOW_THREADS
    }
    free(order); free(starts); free(fill); free(sums); free(counts); free(job.go);
    PyBuffer_Release(&feat); PyBuffer_Release(&resid); PyBuffer_Release(&i1);
    PyBuffer_Release(&i2); PyBuffer_Release(&th); PyBuffer_Release(&best);
    PyBuffer_Release(&leaf_of); PyBuffer_Release(&leaf_sums); PyBuffer_Release(&leaf_counts);
    PyBuffer_Release(&leaves);
    if (failed)
        return PyErr_NoMemory();
    Py_RETURN_NONE;
}

static PyMethodDef methods[] = {
    {"split_sums", split_sums, METH_VARARGS,
     "Left residual sums and counts of every node's candidate splits (sample order)."},
    {"grow_tree", grow_tree, METH_VARARGS,
     "Grow one tree breadth first: best splits, each sample's leaf, leaf sums and counts."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_train", NULL, -1, methods};

PyMODINIT_FUNC PyInit__train(void) {
    pthread_atfork(NULL, NULL, pool_after_fork);
    return PyModule_Create(&module);
}
