/* Board support of the STM32F407 firmware: clocks, USART1, bxCAN1, PWM, SysTick, watchdog and
 * the safe state.  Register-level against RM0090 (see stm32f407_regs.h); no vendor HAL. */
#ifndef BUSR_BOARD_H
#define BUSR_BOARD_H

#include <stddef.h>
#include <stdint.h>

#include "busr_protocol.h" /* the control period */
#include "can_rx_path.h"
#include "stm32f407_regs.h"

/* ---- the board: every pin, the crystal (one header per board, boards/) ---- */
#if defined(BUSR_BOARD_STM32F407VG)
#include "boards/stm32f407vg.h"
#elif defined(BUSR_BOARD_NETDUINOPLUS2)
#include "boards/netduinoplus2.h"
#else
#include "boards/stm32f407zgt6.h" /* the paper's board */
#endif

/* ---- clocks (rcc.c) ---- */
typedef struct {
    uint32_t sysclk_hz;
    uint32_t pclk1_hz;      /* APB1: TIM3/4 (x2 when prescaled), CAN1 */
    uint32_t pclk2_hz;      /* APB2: USART1 */
    uint32_t tim_apb1_hz;   /* timer kernel clock on APB1 */
    int on_pll;             /* 0: HSE or PLL did not lock, running on the 16 MHz HSI */
    int emulated;           /* 1: RCC reads as zero (an emulator): the nominal 168 MHz tree */
} clocks_t;
void clocks_init(clocks_t *out);
/* A pin (BOARD_PIN_*: port base, pin, alternate function) in that function; enables its port. */
void gpio_set_af(uint32_t port_base, unsigned pin, unsigned af, int pull_up);

/* ---- USART1 (usart.c): interrupt-driven receive ring, polled transmit ---- */
void usart1_init(uint32_t pclk2_hz, uint32_t baud);
int usart1_read(void);              /* next received byte, or -1 if none */
int usart1_read_wait(void);         /* sleeps (wfi) until a byte arrives */
void usart1_write(const uint8_t *data, size_t n);
uint32_t usart1_dropped(void);      /* bytes lost to overrun or a full ring */

/* ---- bxCAN1 (bxcan.c) ---- */
typedef struct {
    uint32_t id;      /* 11-bit or 29-bit identifier */
    uint8_t extended; /* 1: 29-bit identifier */
    uint8_t len;      /* 0..8 */
    uint8_t data[8];
} can_frame_t;
/* 0, or -1 if the peripheral never acked.  rx_path: the receive path the FIFO interrupts feed
 * (its robot sets the filters; NULL: receive nothing); a valid STOP enters the safe state
 * (SAFE_ESTOP) inside the e-stop FIFO's interrupt. */
int bxcan_init(uint32_t pclk1_hz, uint32_t bitrate, can_rx_path_t *rx_path);
int bxcan_send(const can_frame_t *f); /* 0 (in a mailbox or queued), or -1 if the transmit queue is full */

/* ---- PWM (pwm.c): TIM3 CH1..4 = thrusters 1..4, TIM4 CH1..4 = servos 1..4 ---- */
#define PWM_PERIOD_US BUSR_CONTROL_PERIOD_US /* one pulse per control step */
#define THRUST_US_MIN 1000u   /* ESC: zero thrust */
#define THRUST_US_MAX 2000u   /* ESC: F_max */
#define SERVO_US_NEUTRAL 1500u
#define SERVO_US_PER_RAD 636u /* +-500 us over +-pi/4 rad (1000/(pi/2) = 636.6), rounded */
void pwm_init(uint32_t tim_clk_hz);
void pwm_thrust_us(unsigned i, uint32_t us);
void pwm_servo_us(unsigned i, uint32_t us);
/* The raw command codes of THRUST_CMD and SERVO_CMD (busr_protocol.h) as pulse widths, and
 * all eight channels driven from them (the one mapping of both deployment modes). */
uint32_t pwm_thrust_code_us(int32_t code);
uint32_t pwm_servo_code_us(int32_t code);
void pwm_apply_codes(const int32_t thrust[4], const int32_t servo[4]);
void pwm_read_us(uint16_t out[8]); /* compare registers: thrusters 1..4, then servos 1..4 (us) */

/* ---- time base (systick.c) ---- */
void systick_init(uint32_t hclk_hz, uint32_t rate_hz);
uint32_t systick_ticks(void);

/* ---- watchdog and safe state (watchdog.c) ---- */
typedef enum { SAFE_NONE = 0, SAFE_BOOT, SAFE_TIMEOUT, SAFE_ESTOP, SAFE_CONTROLLER, SAFE_FAULT } safe_reason_t;
void iwdg_start(uint32_t timeout_ms);
void iwdg_refresh(void);
int iwdg_caused_reset(void);
void safe_state_enter(safe_reason_t reason);  /* zero thrust, neutral servos; callable from faults */
safe_reason_t safe_state_reason(void);
void safe_state_clear(void);

/* ---- RNG (rng.c): 0 and a value that passed the checks, or -1 (no RNG: QEMU, a failed one) ---- */
int rng_read(uint32_t *out);
void rng_weak_seed(uint8_t out[16]); /* boot-to-boot variation when the RNG cannot serve */

/* ---- boot counter (bootlog.c): this boot's number, kept across power cycles in flash ---- */
int bootlog_next(uint32_t *count); /* 0 and the count (1, 2, ...), or -1 if the flash did not keep it */

/* ---- semihosting (semihost.c, only with -DBUSR_SEMIHOSTING: faults on a real board) ---- */
void semihost_exit(int code);

static inline void irq_disable(void) { __asm volatile("cpsid i" ::: "memory"); }
static inline void irq_enable(void) { __asm volatile("cpsie i" ::: "memory"); }
static inline void nvic_enable(unsigned irq, uint8_t prio)
{
    NVIC_IPR(irq) = (uint8_t)(prio << 4); /* 4 priority bits (PM0214 4.2.7) */
    NVIC_ISER(irq >> 5) = 1u << (irq & 31u);
}

#endif
