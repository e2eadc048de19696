/* libFuzzer target: the generated serial deframer (busr_serial_*) under ASan + UBSan.
 *
 * The input is the raw byte stream of a serial line.  Every byte goes through the deframer;
 * every packet it accepts is fed to a receiver node and re-framed, and the re-framed bytes must
 * deframe to the same packet (invariant; a violation aborts).
 */
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include "busr_protocol.h"

static void check(int ok)
{
    if (!ok) {
        abort();
    }
}

int LLVMFuzzerTestOneInput(const uint8_t *in, size_t n)
{
    busr_serial_deframer_t d;
    busr_serial_deframer_t again;
    busr_rx_state_t st;
    busr_rx_config_t cfg = {1u, BUSR_DEFAULT_TIMEOUT_US, BUSR_DEFAULT_MAX_DELTA, NULL, BUSR_DEFAULT_WINDOW};
    size_t i;
    busr_serial_init(&d);
    busr_rx_init(&st);
    for (i = 0u; i < n; i++) {
        busr_ser_result_t r = busr_serial_feed(&d, in[i]);
        check((unsigned)r <= BUSR_SER_CRC);
        check(d.rx.n <= BUSR_SERIAL_MAX_ENCODED && d.rx.buf == d.buf);
        if (r == BUSR_SER_FRAME) {
            uint8_t wire[BUSR_SERIAL_MAX_WIRE];
            size_t w;
            size_t k;
            busr_ser_result_t r2 = BUSR_SER_NONE;
            uint8_t *frame;
            check(d.len <= BUSR_DLC && d.can_id <= 0xFFFFu);
            frame = (uint8_t *)malloc(d.len ? d.len : 1u);
            check(frame != NULL);
            memcpy(frame, d.data, d.len);
            check((unsigned)busr_rx_frame(&st, &cfg, (uint32_t)i * 1000u, d.can_id, frame, d.len)
                  < BUSR_RX_N_RESULTS);
            w = busr_serial_frame(d.can_id, frame, d.len, wire);
            free(frame);
            check(w >= 6u && w <= BUSR_SERIAL_MAX_WIRE);
            busr_serial_init(&again);
            for (k = 0u; k < w; k++) {
                busr_ser_result_t rk = busr_serial_feed(&again, wire[k]);
                if (rk != BUSR_SER_NONE) {
                    check(r2 == BUSR_SER_NONE);
                    r2 = rk;
                }
            }
            check(r2 == BUSR_SER_FRAME && again.can_id == d.can_id && again.len == d.len);
            check(memcmp(again.data, d.data, d.len) == 0);
        }
    }
    return 0;
}
