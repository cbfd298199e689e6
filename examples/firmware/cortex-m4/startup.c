/* Minimal Cortex-M4F startup for QEMU's mps2-an386: vector table, .data copy, FPU on,
 * then newlib's _start (zeroes .bss, sets up semihosting stdio, calls main, exits). */
#include <stdint.h>

extern uint32_t __stack_top;
extern uint32_t __data_load, __data_start, __data_end;   /* from the linker script */
extern void _start(void);           /* newlib crt0 (rdimon): zero .bss, init, main, exit */

void Reset_Handler(void);
void Default_Handler(void);

void Default_Handler(void)
{
    for (;;) {
    }
}

void Reset_Handler(void)
{
    /* CPACR: full access to CP10/CP11 (the single-precision FPU) before any float code. */
    volatile uint32_t *cpacr = (volatile uint32_t *)0xE000ED88u;
    const uint32_t *src = &__data_load;
    uint32_t *dst = &__data_start;
    *cpacr |= (0xFu << 20);
    while (dst < &__data_end) *dst++ = *src++;    /* .data: flash image -> RAM */
    __asm volatile("dsb\n\tisb");
    _start();
    for (;;) {
    }
}

__attribute__((section(".isr_vector"), used))
void (*const vector_table[16])(void) = {
    (void (*)(void))(&__stack_top), Reset_Handler, Default_Handler, Default_Handler,
    Default_Handler, Default_Handler, Default_Handler, 0, 0, 0, 0, Default_Handler,
    Default_Handler, 0, Default_Handler, Default_Handler,
};
