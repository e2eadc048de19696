/* PIL entry point of the STM32F407 firmware: the real board bring-up, then the PIL server on
 * USART1 (the host drives the plant and compares every output bit). */
#include "board.h"
#include "busr_protocol.h"
#include "pil_server.h"

static int uart_read(void *ctx)
{
    (void)ctx;
    return usart1_read_wait();
}

static void uart_write(void *ctx, const uint8_t *data, size_t n)
{
    (void)ctx;
    usart1_write(data, n);
}

int main(void)
{
    clocks_t clk;
    clocks_init(&clk);
    pwm_init(clk.tim_apb1_hz);
    safe_state_enter(SAFE_BOOT);
    usart1_init(clk.pclk2_hz, BUSR_SERIAL_BAUD);
    (void)bxcan_init(clk.pclk1_hz, BUSR_CAN_BITRATE, NULL); /* transmit only */
    irq_enable();
    const pil_transport_t t = {uart_read, uart_write, 0, "stm32f407", 0};
    int code = pil_serve(&t);
    safe_state_enter(SAFE_NONE);
    semihost_exit(code);
    return 0;
}
