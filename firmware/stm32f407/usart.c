/* USART1 on PA9 (TX) / PA10 (RX), 8N1 (RM0090 30.6).  Receive: RXNE interrupt into a ring
 * buffer; transmit: polled on TXE.  QEMU models no baud rate, silicon needs BRR. */
#include "board.h"

/* power of two, and more than one loop period at the line rate (921600 baud, 10 bits a byte,
 * 20 ms: 1843 bytes), so a burst of frames the loop drains only at its next tick is not cut */
#define RX_RING 2048u

static volatile uint8_t rx_ring[RX_RING];
static volatile uint32_t rx_head; /* written by the ISR */
static volatile uint32_t rx_tail; /* written by the reader */
static volatile uint32_t rx_dropped;

void usart1_init(uint32_t pclk2_hz, uint32_t baud)
{
    RCC_AHB1ENR |= RCC_AHB1ENR_GPIOAEN;
    RCC_APB2ENR |= RCC_APB2ENR_USART1EN;
    gpio_set_af(GPIOA_BASE, 9u, USART1_AF, 0);
    gpio_set_af(GPIOA_BASE, 10u, USART1_AF, 1);
    USART1_CR1 = 0;
    USART1_CR2 = 0; /* 1 stop bit */
    USART1_CR3 = 0; /* no flow control */
    /* oversampling by 16: USARTDIV = f / (16 baud), BRR = mantissa:fraction(4) = f / baud (30.3.4) */
    USART1_BRR = (pclk2_hz + baud / 2u) / baud;
    rx_head = rx_tail = 0;
    USART1_CR1 = USART_CR1_UE | USART_CR1_TE | USART_CR1_RE | USART_CR1_RXNEIE;
    nvic_enable(IRQ_USART1, 2u);
}

void USART1_IRQHandler(void)
{
    uint32_t sr = USART1_SR;
    if (sr & (USART_SR_RXNE | USART_SR_ORE)) {
        uint8_t byte = (uint8_t)USART1_DR; /* reading DR clears RXNE and ORE */
        if (sr & USART_SR_ORE) {
            rx_dropped++;
        }
        uint32_t head = rx_head;
        if (head - rx_tail < RX_RING) {
            rx_ring[head & (RX_RING - 1u)] = byte;
            rx_head = head + 1u;
        } else {
            rx_dropped++;
        }
    }
}

int usart1_read(void)
{
    uint32_t tail = rx_tail;
    if (tail == rx_head) {
        return -1;
    }
    int byte = rx_ring[tail & (RX_RING - 1u)];
    rx_tail = tail + 1u;
    return byte;
}

int usart1_read_wait(void)
{
    for (;;) {
        int byte = usart1_read();
        if (byte >= 0) {
            return byte;
        }
        /* sleep until the next interrupt; with PRIMASK set a pending IRQ still wakes WFI,
         * so a byte arriving between the check and the wfi is not missed (PM0214 2.5.2) */
        irq_disable();
        if (rx_tail == rx_head) {
            __asm volatile("wfi");
        }
        irq_enable();
    }
}

void usart1_write(const uint8_t *data, size_t n)
{
    for (size_t i = 0; i < n; i++) {
        while (!(USART1_SR & USART_SR_TXE)) {
        }
        USART1_DR = data[i];
    }
}

uint32_t usart1_dropped(void) { return rx_dropped; }
