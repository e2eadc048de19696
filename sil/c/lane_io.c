/*
 * SIL lane glue (see lane_io.h).  A value becomes the raw bits of its field's type: F32 and
 * F64 columns are copied bit for bit into fields of the same type; integer columns (bool,
 * int32, int64) keep their low 32 bits in an int32 field (two's complement, as numpy's
 * cast); compared, an int64 value must be the field's value itself (one beyond int32 differs
 * from every field).  The Python side (sil.lane_io) only pairs kinds this way.  The lanes go in blocks
 * small enough for their structs to stay in the L1 cache while every column passes over them,
 * each column one loop with its kind decided outside the loop.
 */
#include "lane_io.h"

#include <string.h>

#define BLOCK 64u /* lanes per block */

/* The 32-bit word of lane `lane` of an integer or F32 column. */
static uint32_t word_at(const unsigned char *src, ptrdiff_t stride, int kind, size_t lane)
{
    const unsigned char *p = src + (ptrdiff_t)lane * stride;
    uint32_t word = 0;
    int64_t wide = 0;
    if (kind == SIL_BOOL) {
        return *p != 0;
    }
    if (kind == SIL_I64) {
        memcpy(&wide, p, sizeof wide);
        return (uint32_t)(uint64_t)wide;
    }
    memcpy(&word, p, sizeof word);
    return word;
}

static uint64_t wide_at(const unsigned char *src, ptrdiff_t stride, size_t lane)
{
    uint64_t wide = 0;
    memcpy(&wide, src + (ptrdiff_t)lane * stride, sizeof wide);
    return wide;
}

/* The bits in which an int64 column's value differs from the int32 field's, sign-extended. */
static uint64_t int64_xor(const unsigned char *field, const unsigned char *src, ptrdiff_t stride, size_t lane)
{
    int32_t narrow = 0;
    memcpy(&narrow, field, sizeof narrow);
    return wide_at(src, stride, lane) ^ (uint64_t)(int64_t)narrow;
}

/* One column into 32-bit fields; `kind` is a constant in each call below, so each loop is
 * compiled for its kind. */
static void scatter_words(size_t lanes, unsigned char *field, size_t size, const unsigned char *src,
                          ptrdiff_t stride, int kind)
{
    size_t lane;
    for (lane = 0; lane < lanes; ++lane, field += size) {
        const uint32_t word = word_at(src, stride, kind, lane);
        memcpy(field, &word, sizeof word);
    }
}

/* Lanes first .. first + lanes - 1 of every column. */
static void scatter_block(size_t first, size_t lanes, unsigned char *structs, size_t size,
                          const sil_column *columns, size_t count)
{
    size_t k;
    size_t lane;
    for (k = 0; k < count; ++k) {
        const sil_column *c = &columns[k];
        const unsigned char *src = (const unsigned char *)c->src + (ptrdiff_t)first * c->stride;
        unsigned char *field = structs + first * size + c->offset;
        switch (c->src_kind) {
        case SIL_F64:
            for (lane = 0; lane < lanes; ++lane, field += size) {
                const uint64_t wide = wide_at(src, c->stride, lane);
                memcpy(field, &wide, sizeof wide);
            }
            break;
        case SIL_BOOL:
            scatter_words(lanes, field, size, src, c->stride, SIL_BOOL);
            break;
        case SIL_I64:
            scatter_words(lanes, field, size, src, c->stride, SIL_I64);
            break;
        default: /* SIL_I32, SIL_F32 */
            scatter_words(lanes, field, size, src, c->stride, SIL_I32);
            break;
        }
    }
}

void sil_scatter(size_t lanes, void *structs, size_t size, const sil_column *columns, size_t count)
{
    size_t first;
    for (first = 0; first < lanes; first += BLOCK) {
        const size_t block = lanes - first < BLOCK ? lanes - first : BLOCK;
        scatter_block(first, block, (unsigned char *)structs, size, columns, count);
    }
}

static int64_t compare_words(size_t lanes, const unsigned char *field, size_t size,
                             const unsigned char *src, ptrdiff_t stride, int kind, int64_t *per_lane)
{
    int64_t total = 0;
    size_t lane;
    for (lane = 0; lane < lanes; ++lane, field += size) {
        uint32_t word = 0;
        int differs;
        memcpy(&word, field, sizeof word);
        differs = word != word_at(src, stride, kind, lane);
        per_lane[lane] += differs;
        total += differs;
    }
    return total;
}

static int64_t compare_block(size_t first, size_t lanes, const unsigned char *structs, size_t size,
                             const sil_column *columns, size_t count, int64_t *per_lane)
{
    int64_t total = 0;
    size_t k;
    size_t lane;
    for (k = 0; k < count; ++k) {
        const sil_column *c = &columns[k];
        const unsigned char *src = (const unsigned char *)c->src + (ptrdiff_t)first * c->stride;
        const unsigned char *field = structs + first * size + c->offset;
        switch (c->src_kind) {
        case SIL_F64:
            for (lane = 0; lane < lanes; ++lane, field += size) {
                uint64_t wide = 0;
                int differs;
                memcpy(&wide, field, sizeof wide);
                differs = wide != wide_at(src, c->stride, lane);
                per_lane[lane] += differs;
                total += differs;
            }
            break;
        case SIL_BOOL:
            total += compare_words(lanes, field, size, src, c->stride, SIL_BOOL, per_lane);
            break;
        case SIL_I64:
            for (lane = 0; lane < lanes; ++lane, field += size) {
                const int differs = int64_xor(field, src, c->stride, lane) != 0;
                per_lane[lane] += differs;
                total += differs;
            }
            break;
        default: /* SIL_I32, SIL_F32 */
            total += compare_words(lanes, field, size, src, c->stride, SIL_I32, per_lane);
            break;
        }
    }
    return total;
}

/* The OR of field ^ value over the lanes of one 32-bit column. */
static uint32_t xor_words(size_t lanes, const unsigned char *field, size_t size, const unsigned char *src,
                          ptrdiff_t stride, int kind)
{
    uint32_t differs = 0;
    size_t lane;
    for (lane = 0; lane < lanes; ++lane, field += size) {
        uint32_t word = 0;
        memcpy(&word, field, sizeof word);
        differs |= word ^ word_at(src, stride, kind, lane);
    }
    return differs;
}

/* Whether some lane of some column differs: the XORs of every pair ORed, no per-lane count. */
static int any_differs(size_t first, size_t lanes, const unsigned char *structs, size_t size,
                       const sil_column *columns, size_t count)
{
    uint64_t differs = 0;
    size_t k;
    size_t lane;
    for (k = 0; k < count; ++k) {
        const sil_column *c = &columns[k];
        const unsigned char *src = (const unsigned char *)c->src + (ptrdiff_t)first * c->stride;
        const unsigned char *field = structs + first * size + c->offset;
        switch (c->src_kind) {
        case SIL_F64:
            for (lane = 0; lane < lanes; ++lane, field += size) {
                uint64_t wide = 0;
                memcpy(&wide, field, sizeof wide);
                differs |= wide ^ wide_at(src, c->stride, lane);
            }
            break;
        case SIL_BOOL:
            differs |= xor_words(lanes, field, size, src, c->stride, SIL_BOOL);
            break;
        case SIL_I64:
            for (lane = 0; lane < lanes; ++lane, field += size) {
                differs |= int64_xor(field, src, c->stride, lane);
            }
            break;
        default: /* SIL_I32, SIL_F32 */
            differs |= xor_words(lanes, field, size, src, c->stride, SIL_I32);
            break;
        }
    }
    return differs != 0;
}

int64_t sil_compare(size_t lanes, const void *structs, size_t size, const sil_column *columns,
                    size_t count, int64_t *per_lane)
{
    int64_t total = 0;
    size_t first;
    for (first = 0; first < lanes; first += BLOCK) {
        const size_t block = lanes - first < BLOCK ? lanes - first : BLOCK;
        if (!any_differs(first, block, (const unsigned char *)structs, size, columns, count)) {
            continue; /* the common case: one pass without per-lane counts */
        }
        total += compare_block(first, block, (const unsigned char *)structs, size, columns, count,
                               per_lane + first);
    }
    return total;
}
