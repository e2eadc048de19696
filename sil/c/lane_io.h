/*
 * SIL lane glue: numpy columns (one value per lane) into and out of arrays of the
 * controller's C structs, and the raw-bit comparison of a struct array with the reference's
 * columns.  Harness code of sil.lane_io; the controller never links it.
 */
#ifndef SIL_LANE_IO_H
#define SIL_LANE_IO_H

#include <stddef.h>
#include <stdint.h>

/* element kinds of a column (source) and of a struct field (destination) */
#define SIL_BOOL 0 /* uint8 0 / 1 (numpy bool) */
#define SIL_I32 1
#define SIL_I64 2
#define SIL_F32 3
#define SIL_F64 4

/* One column: lane l's value is at src + l * stride (stride 0: one value for every lane);
 * it goes to (or is compared with) the field at byte offset `offset` of each struct, a double
 * for an F64 column, a 32-bit field (int32_t or float) otherwise. */
typedef struct {
    const void *src;
    ptrdiff_t stride;
    int src_kind;
    size_t offset;
} sil_column;

/* Write every column into its field of structs[0 .. lanes-1] (each `size` bytes). */
void sil_scatter(size_t lanes, void *structs, size_t size, const sil_column *columns, size_t count);

/* Add to per_lane[l] how many columns differ from their field of structs[l] as raw bits;
 * returns the total. */
int64_t sil_compare(size_t lanes, const void *structs, size_t size, const sil_column *columns,
                    size_t count, int64_t *per_lane);

#endif
