/*
 * birthsim microcontroller start-up: the vector table, the reset handler (.data copied from
 * flash, .bss zeroed, the FPU enabled), semihosting output and exit (ARM semihosting: BKPT
 * 0xAB, SYS_WRITE0 and SYS_EXIT; QEMU's -semihosting terminates with the exit status).
 */
#include "birthsim_mcu_rt.h"

extern unsigned long _sidata[], _sdata[], _edata[], _sbss[], _ebss[], _sstack[], _estack[];
int main(void);

#define SYS_WRITE0 0x04
#define SYS_EXIT 0x18
#define ADP_STOPPED_APPLICATION_EXIT 0x20026
#define ADP_STOPPED_RUNTIME_ERROR 0x20023
#define CPACR (*(volatile unsigned long *)0xE000ED88UL)

static int semihost(int op, const void *arg) {
    register int r0 __asm__("r0") = op;
    register const void *r1 __asm__("r1") = arg;
    __asm__ volatile("bkpt 0xAB" : "+r"(r0) : "r"(r1) : "memory");
    return r0;
}

void bsm_write(const char *s) { semihost(SYS_WRITE0, s); }

void bsm_exit(int status) {
    semihost(SYS_EXIT, (const void *)(status ? ADP_STOPPED_RUNTIME_ERROR : ADP_STOPPED_APPLICATION_EXIT));
    for (;;) {
    }
}

/* SysTick, free-running on the processor clock (24-bit down counter) */
#define SYST_CSR (*(volatile unsigned long *)0xE000E010UL)
#define SYST_RVR (*(volatile unsigned long *)0xE000E014UL)
#define SYST_CVR (*(volatile unsigned long *)0xE000E018UL)
unsigned long bsm_clock(void) { return SYST_CVR; }
unsigned long bsm_clock_elapsed(unsigned long from, unsigned long to) { return (from - to) & 0xFFFFFFUL; }

unsigned long bsm_stack_reserved(void) { return (unsigned long)((char *)_estack - (char *)_sstack); }

/* the stack is painted before main; the deepest word overwritten is the most it used */
#define PAINT 0xA5C3A5C3UL
unsigned long bsm_stack_used(void) {
    const unsigned long *p = _sstack;
    while (p < _estack && *p == PAINT) ++p;
    return (unsigned long)((const char *)_estack - (const char *)p);
}

void Reset_Handler(void) {
    unsigned long *src = _sidata, *dst = _sdata, *sp;
    while (dst < _edata) *dst++ = *src++;
    for (dst = _sbss; dst < _ebss; ++dst) *dst = 0;
    /* paint the stack below this frame */
    __asm__ volatile("mov %0, sp" : "=r"(sp));
    for (dst = _sstack; dst < sp - 16; ++dst) *dst = PAINT;
    CPACR |= 0xFUL << 20;   /* CP10, CP11: full access to the FPU */
    SYST_RVR = 0xFFFFFFUL;
    SYST_CVR = 0;
    SYST_CSR = 5;           /* processor clock, no interrupt, enabled */
    __asm__ volatile("dsb\n\tisb" ::: "memory");
    bsm_exit(main());
}

static void fault_handler(void) {
    bsm_write("FAULT\n");
    bsm_exit(3);
}

/* the initial stack pointer, then the 15 system exceptions (reset, NMI, faults, SVC, PendSV, SysTick) */
struct bsm_vector_table {
    unsigned long *sp;
    void (*handler[15])(void);
};
__attribute__((section(".isr_vector"), used)) const struct bsm_vector_table bsm_vectors = {
    _estack,
    {Reset_Handler, fault_handler, fault_handler, fault_handler, fault_handler, fault_handler, 0, 0, 0, 0,
     fault_handler, fault_handler, 0, fault_handler, fault_handler},
};
