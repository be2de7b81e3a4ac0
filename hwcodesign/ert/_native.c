/* The ERT core's compiled helpers: the .dat tokenizer, the per-cascade forest walk, and the
 * two inner loops of tree fitting.
 *
 * The first two are inherently sequential (a token's position depends on every token before
 * it; dlib's leaf sums must be added in tree order to round as dlib rounds).  The training
 * loops are many small gathers and row updates that numpy can only do as a dozen separate
 * passes over the samples (measured: ~8 ms a tree in numpy, ~2 ms with these).  Everything around them is
 * numpy; shapes and dtypes are checked by the Python callers.
 *
 * dlib writes every integer as one control byte (bit 7: negative; bits 0-3: number of
 * magnitude bytes that follow, little-endian) and floats as two such integers (mantissa,
 * exponent).  A shape predictor file is therefore one flat stream of these tokens; splitting
 * it is inherently sequential, so it is done here in C and the structure is parsed in numpy.
 *
 * tokenize(data, start) -> (values: bytes of int64, lengths: bytes of uint8)
 *     Raises ValueError("<byte offset>:<reason>") on an invalid or truncated token.
 * encode(values: buffer of int64) -> bytes
 *     The inverse: each value as its shortest token (zero is one magnitude byte).
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <stdint.h>
#include <math.h>
#include <string.h>

#if defined(__GNUC__) || defined(__clang__)
#define PREFETCH(p) __builtin_prefetch(p)
#else
#define PREFETCH(p) ((void)0)
#endif

static int token_size(unsigned char control) {
    if (control & 0x70) return -1;          /* bits dlib never sets */
    int n = control & 0x0F;
    return (n >= 1 && n <= 8) ? n : -1;
}

static PyObject *tokenize(PyObject *self, PyObject *args) {
    Py_buffer buf;
    Py_ssize_t start = 0;
    if (!PyArg_ParseTuple(args, "y*|n", &buf, &start)) return NULL;
    const unsigned char *p = (const unsigned char *)buf.buf;
    const Py_ssize_t n = buf.len;
    if (start < 0 || start > n) {
        PyBuffer_Release(&buf);
        PyErr_SetString(PyExc_ValueError, "0:start offset outside the data");
        return NULL;
    }

    /* First pass: validate and count, so the output is allocated exactly once. */
    Py_ssize_t count = 0;
    for (Py_ssize_t i = start; i < n; ++count) {
        int size = token_size(p[i]);
        if (size < 0) {
            PyBuffer_Release(&buf);
            return PyErr_Format(PyExc_ValueError, "%zd:invalid integer control byte 0x%02x", i, p[i]);
        }
        if (i + 1 + size > n) {
            PyBuffer_Release(&buf);
            return PyErr_Format(PyExc_ValueError, "%zd:integer needs %d bytes but the data ends", i, size);
        }
        if (size == 8 && (p[i + 8] & 0x80)) {
            PyBuffer_Release(&buf);
            return PyErr_Format(PyExc_ValueError, "%zd:integer does not fit in 63 bits", i);
        }
        i += 1 + size;
    }

    PyObject *values = PyBytes_FromStringAndSize(NULL, count * (Py_ssize_t)sizeof(int64_t));
    PyObject *lengths = PyBytes_FromStringAndSize(NULL, count);
    if (!values || !lengths) {
        Py_XDECREF(values);
        Py_XDECREF(lengths);
        PyBuffer_Release(&buf);
        return NULL;
    }
    int64_t *out = (int64_t *)PyBytes_AS_STRING(values);
    unsigned char *len = (unsigned char *)PyBytes_AS_STRING(lengths);
    Py_ssize_t i = start;
    for (Py_ssize_t k = 0; k < count; ++k) {
        const unsigned char control = p[i];
        const int size = control & 0x0F;
        uint64_t magnitude = 0;
        for (int b = size; b >= 1; --b) magnitude = (magnitude << 8) | p[i + b];
        out[k] = (control & 0x80) ? -(int64_t)magnitude : (int64_t)magnitude;
        len[k] = (unsigned char)(1 + size);
        i += 1 + size;
    }
    PyBuffer_Release(&buf);
    return Py_BuildValue("(NN)", values, lengths);
}

static PyObject *encode(PyObject *self, PyObject *args) {
    Py_buffer buf;
    if (!PyArg_ParseTuple(args, "y*", &buf)) return NULL;
    const int64_t *v = (const int64_t *)buf.buf;
    const Py_ssize_t count = buf.len / (Py_ssize_t)sizeof(int64_t);
    PyObject *out = PyBytes_FromStringAndSize(NULL, count * 9);  /* worst case, shrunk below */
    if (!out) {
        PyBuffer_Release(&buf);
        return NULL;
    }
    unsigned char *p = (unsigned char *)PyBytes_AS_STRING(out);
    Py_ssize_t n = 0;
    for (Py_ssize_t k = 0; k < count; ++k) {
        uint64_t magnitude = v[k] < 0 ? (uint64_t)0 - (uint64_t)v[k] : (uint64_t)v[k];
        const Py_ssize_t control = n++;
        int size = 0;
        do {
            p[n++] = (unsigned char)(magnitude & 0xFF);
            magnitude >>= 8;
            ++size;
        } while (magnitude != 0);
        p[control] = (unsigned char)(size | (v[k] < 0 ? 0x80 : 0));
    }
    PyBuffer_Release(&buf);
    if (_PyBytes_Resize(&out, n) < 0) return NULL;
    return out;
}

/* forest_sum(feat, idx1, idx2, thresh, leaves, n_trees, depth, current)
 *
 * Walk every tree of one cascade for every face and add the reached leaf to that face's shape,
 * tree after tree in float32 -- the order, and so the rounding, of dlib's shape_predictor.
 * feat: uint8 (B, P) pixel values; idx1/idx2: intp (T*S,) pool indices; thresh: float32 (T*S,);
 * leaves: float32 (T*L, 2N); current: float32 (B, 2N), updated in place.  Shapes are checked by
 * the Python caller (hwcodesign.ert.predictor).
 */
static PyObject *forest_sum(PyObject *self, PyObject *args) {
    Py_buffer feat, idx1, idx2, thresh, leaves, current;
    Py_ssize_t n_trees, depth;
    if (!PyArg_ParseTuple(args, "y*y*y*y*y*nnw*", &feat, &idx1, &idx2, &thresh, &leaves,
                          &n_trees, &depth, &current))
        return NULL;
    const Py_ssize_t splits = ((Py_ssize_t)1 << depth) - 1;
    const Py_ssize_t width = current.len / (Py_ssize_t)sizeof(float);
    const Py_ssize_t n_leaf_values = leaves.len / (Py_ssize_t)sizeof(float);
    const Py_ssize_t dim = n_leaf_values / (n_trees * (splits + 1));
    const Py_ssize_t faces = width / dim;
    const Py_ssize_t pool = feat.len / (faces ? faces : 1);
    const uint8_t *f = (const uint8_t *)feat.buf;
    const Py_ssize_t *i1 = (const Py_ssize_t *)idx1.buf, *i2 = (const Py_ssize_t *)idx2.buf;
    const float *th = (const float *)thresh.buf, *lv = (const float *)leaves.buf;
    float *cur = (float *)current.buf;
    Py_BEGIN_ALLOW_THREADS
    /* Tree-major: one tree's leaves stay in cache while every face adds its leaf; each face
     * still adds its leaves in tree order. */
    for (Py_ssize_t t = 0; t < n_trees; ++t) {
        const Py_ssize_t base = t * splits;
        const float *tree_leaves = lv + t * (splits + 1) * dim;
        for (Py_ssize_t b = 0; b < faces; ++b) {
            const uint8_t *fb = f + b * pool;
            Py_ssize_t node = 0;
            while (node < splits) {
                const float diff = (float)((int)fb[i1[base + node]] - (int)fb[i2[base + node]]);
                node = diff > th[base + node] ? 2 * node + 1 : 2 * node + 2;
            }
            const float *restrict leaf = tree_leaves + (node - splits) * dim;
            float *restrict cb = cur + b * dim;
            for (Py_ssize_t k = 0; k < dim; ++k) cb[k] += leaf[k];
        }
    }
    Py_END_ALLOW_THREADS
    PyBuffer_Release(&feat);
    PyBuffer_Release(&idx1);
    PyBuffer_Release(&idx2);
    PyBuffer_Release(&thresh);
    PyBuffer_Release(&leaves);
    PyBuffer_Release(&current);
    Py_RETURN_NONE;
}

/* cascade_one(image, width, height, geometry, p, q, anchor, deltas, idx1, idx2, thresh,
 *             leaves, n_trees, depth, current)
 *
 * One cascade of the float predictor for ONE face, after the similarity fit (p, q: float64,
 * computed by the caller with the batched path's own numpy code): the feature pixels, the forest
 * walk and the leaf sums, in C.  It performs the very float operations of the numpy path
 * (hwcodesign.ert.predictor: FaceBatch.features, forest_sum), in the same order and types, so
 * that the landmarks are bit-identical: A = [[a, -b], [b, a]] with a, b = p, q rounded to
 * float32; u = (a*dx + (-b)*dy) + anchor in float32; the pixel floor(scale * (double)u + origin
 * + 0.5) in float64 (the build uses -ffp-contract=off so that no multiply-add is fused).
 * The walk first finds every tree's leaf (independent trees overlap in the CPU), then adds the
 * leaves in tree order with the next ones prefetched: a cascade's leaves are megabytes, and the
 * time per face is the memory latency of fetching them, not arithmetic.
 * image: uint8 (height, width); geometry: float64 (left, top, scale_x, scale_y); anchor intp
 * (P,); deltas float32 (P, 2); current float32 (2N,), updated in place.  Shapes are checked by
 * the Python caller.
 */
static PyObject *cascade_one(PyObject *self, PyObject *args) {
    Py_buffer img, geo, anc, dlt, idx1, idx2, thresh, leaves, current;
    Py_ssize_t width, height, n_trees, depth;
    double p, q;
    if (!PyArg_ParseTuple(args, "y*nny*ddy*y*y*y*y*y*nnw*", &img, &width, &height, &geo, &p, &q,
                          &anc, &dlt, &idx1, &idx2, &thresh, &leaves, &n_trees, &depth,
                          &current))
        return NULL;
    const Py_ssize_t dim = current.len / (Py_ssize_t)sizeof(float);
    const Py_ssize_t pool = anc.len / (Py_ssize_t)sizeof(Py_ssize_t);
    const Py_ssize_t splits = ((Py_ssize_t)1 << depth) - 1;
    uint8_t *feat = (uint8_t *)PyMem_Malloc((size_t)(pool ? pool : 1));
    Py_ssize_t *leaf_row = (Py_ssize_t *)PyMem_Malloc((size_t)(n_trees ? n_trees : 1) *
                                                      sizeof(Py_ssize_t));
    if (!feat || !leaf_row) {
        PyMem_Free(feat);
        PyMem_Free(leaf_row);
        PyBuffer_Release(&img); PyBuffer_Release(&geo); PyBuffer_Release(&anc);
        PyBuffer_Release(&dlt); PyBuffer_Release(&idx1); PyBuffer_Release(&idx2);
        PyBuffer_Release(&thresh); PyBuffer_Release(&leaves); PyBuffer_Release(&current);
        return PyErr_NoMemory();
    }
    const uint8_t *pixels = (const uint8_t *)img.buf;
    const double *g = (const double *)geo.buf;
    const Py_ssize_t *anchor = (const Py_ssize_t *)anc.buf;
    const float *d = (const float *)dlt.buf;
    const Py_ssize_t *i1 = (const Py_ssize_t *)idx1.buf, *i2 = (const Py_ssize_t *)idx2.buf;
    const float *th = (const float *)thresh.buf, *lv = (const float *)leaves.buf;
    float *cur = (float *)current.buf;
    Py_BEGIN_ALLOW_THREADS
    const float a = (float)p, b = (float)q;
    const float nb = -b;
    const double left = g[0], top = g[1], sx = g[2], sy = g[3];
    for (Py_ssize_t j = 0; j < pool; ++j) {
        const float dx = d[2 * j], dy = d[2 * j + 1];
        const float ux = (a * dx + nb * dy) + cur[2 * anchor[j]];
        const float uy = (b * dx + a * dy) + cur[2 * anchor[j] + 1];
        const double px = floor(sx * (double)ux + left + 0.5);
        const double py = floor(sy * (double)uy + top + 0.5);
        feat[j] = (px >= 0 && py >= 0 && px < (double)width && py < (double)height)
                      ? pixels[(Py_ssize_t)py * width + (Py_ssize_t)px] : 0;
    }
    for (Py_ssize_t t = 0; t < n_trees; ++t) {
        const Py_ssize_t base = t * splits;
        Py_ssize_t node = 0;
        while (node < splits) {
            const float diff = (float)((int)feat[i1[base + node]] - (int)feat[i2[base + node]]);
            node = diff > th[base + node] ? 2 * node + 1 : 2 * node + 2;
        }
        leaf_row[t] = t * (splits + 1) + node - splits;
    }
    enum { AHEAD = 6 };
    for (Py_ssize_t t = 0; t < n_trees; ++t) {
        if (t + AHEAD < n_trees) {
            const char *next = (const char *)(lv + leaf_row[t + AHEAD] * dim);
            for (Py_ssize_t off = 0; off < dim * (Py_ssize_t)sizeof(float); off += 64)
                PREFETCH(next + off);
        }
        const float *restrict leaf = lv + leaf_row[t] * dim;
        float *restrict c = cur;
        for (Py_ssize_t k = 0; k < dim; ++k) c[k] += leaf[k];
    }
    Py_END_ALLOW_THREADS
    PyMem_Free(feat);
    PyMem_Free(leaf_row);
    PyBuffer_Release(&img); PyBuffer_Release(&geo); PyBuffer_Release(&anc);
    PyBuffer_Release(&dlt); PyBuffer_Release(&idx1); PyBuffer_Release(&idx2);
    PyBuffer_Release(&thresh); PyBuffer_Release(&leaves); PyBuffer_Release(&current);
    Py_RETURN_NONE;
}

/* split_mask(feat, node_of, i1, i2, th, k, mask, counts)
 *
 * The go-left indicators of every node's candidate splits, laid out for one matrix product
 * with the residuals: row s of mask float32 (S, nodes * (k + 1)) holds, in the block of
 * sample s's node n, 1.0 for each candidate j with pixel[i1] - pixel[i2] > th (column
 * n*(k+1) + j) and 1.0 in the block's last column (membership, for the node's own sum); every
 * other entry is 0.  counts int64 (nodes * (k + 1),) gets the column sums.  feat uint8
 * (S, P); node_of intp (S,); i1/i2 intp and th float32 (nodes, k).
 */
static PyObject *split_mask(PyObject *self, PyObject *args) {
    Py_buffer feat, node_of, i1, i2, th, mask, counts;
    Py_ssize_t k;
    if (!PyArg_ParseTuple(args, "y*y*y*y*y*nw*w*", &feat, &node_of, &i1, &i2, &th, &k, &mask,
                          &counts))
        return NULL;
    const Py_ssize_t samples = node_of.len / (Py_ssize_t)sizeof(Py_ssize_t);
    const Py_ssize_t cols = samples ? mask.len / (Py_ssize_t)sizeof(float) / samples : 0;
    const Py_ssize_t pool = samples ? feat.len / samples : 0;
    const uint8_t *f = (const uint8_t *)feat.buf;
    const Py_ssize_t *node = (const Py_ssize_t *)node_of.buf;
    const Py_ssize_t *a = (const Py_ssize_t *)i1.buf, *b = (const Py_ssize_t *)i2.buf;
    const float *t = (const float *)th.buf;
    float *m = (float *)mask.buf;
    int64_t *cnt = (int64_t *)counts.buf;
    Py_BEGIN_ALLOW_THREADS
    memset(cnt, 0, (size_t)cols * sizeof(int64_t));
    for (Py_ssize_t s = 0; s < samples; ++s) {
        const uint8_t *fs = f + s * pool;
        float *row = m + s * cols;
        memset(row, 0, (size_t)cols * sizeof(float));
        const Py_ssize_t n = node[s];
        float *block = row + n * (k + 1);
        int64_t *block_cnt = cnt + n * (k + 1);
        for (Py_ssize_t j = 0; j < k; ++j) {
            const Py_ssize_t c = n * k + j;
            const int left = (float)((int)fs[a[c]] - (int)fs[b[c]]) > t[c];
            block[j] = (float)left;
            block_cnt[j] += left;
        }
        block[k] = 1.0f;
        ++block_cnt[k];
    }
    Py_END_ALLOW_THREADS
    PyBuffer_Release(&feat);
    PyBuffer_Release(&node_of);
    PyBuffer_Release(&i1);
    PyBuffer_Release(&i2);
    PyBuffer_Release(&th);
    PyBuffer_Release(&mask);
    PyBuffer_Release(&counts);
    Py_RETURN_NONE;
}

/* apply_leaves(leaves, leaf_of, present, target, resid)
 *
 * Add each sample's leaf to its shape, which the trainer keeps as target - resid: where the
 * sample has a coordinate its residual shrinks (resid -= leaf); where it lacks it, the target
 * follows the shape (target += leaf) so that the residual stays zero.  leaves float32 (L, D);
 * leaf_of intp (S,); present uint8 (S, D); target, resid float32 (S, D).
 */
static PyObject *apply_leaves(PyObject *self, PyObject *args) {
    Py_buffer leaves, leaf_of, present, target, resid;
    if (!PyArg_ParseTuple(args, "y*y*y*w*w*", &leaves, &leaf_of, &present, &target, &resid))
        return NULL;
    const Py_ssize_t samples = leaf_of.len / (Py_ssize_t)sizeof(Py_ssize_t);
    const Py_ssize_t dim = samples ? resid.len / (Py_ssize_t)sizeof(float) / samples : 0;
    const float *lv = (const float *)leaves.buf;
    const Py_ssize_t *leaf = (const Py_ssize_t *)leaf_of.buf;
    const unsigned char *pr = (const unsigned char *)present.buf;
    float *tg = (float *)target.buf, *r = (float *)resid.buf;
    Py_BEGIN_ALLOW_THREADS
    for (Py_ssize_t s = 0; s < samples; ++s) {
        const float *restrict l = lv + leaf[s] * dim;
        float *restrict t = tg + s * dim, *restrict rs = r + s * dim;
        const unsigned char *restrict p = pr + s * dim;
        for (Py_ssize_t d = 0; d < dim; ++d) {
            if (p[d])
                rs[d] -= l[d];
            else
                t[d] += l[d];
        }
    }
    Py_END_ALLOW_THREADS
    PyBuffer_Release(&leaves); PyBuffer_Release(&leaf_of); PyBuffer_Release(&present);
    PyBuffer_Release(&target); PyBuffer_Release(&resid);
    Py_RETURN_NONE;
}

static PyMethodDef methods[] = {
    {"split_mask", split_mask, METH_VARARGS, "Go-left indicators of candidate splits."},
    {"apply_leaves", apply_leaves, METH_VARARGS, "Add leaves to shapes, refresh residuals."},
    {"cascade_one", cascade_one, METH_VARARGS, "One cascade for one face, in C."},
    {"forest_sum", forest_sum, METH_VARARGS, "Evaluate one cascade's trees, adding leaves in order."},
    {"encode", encode, METH_VARARGS, "Encode int64 values as dlib integer tokens."},
    {"tokenize", tokenize, METH_VARARGS, "Split dlib-serialized integers into int64 values."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_native", NULL, -1, methods};

PyMODINIT_FUNC PyInit__native(void) { return PyModule_Create(&module); }
