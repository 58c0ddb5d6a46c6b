/* birthsim microcontroller run time (startup.c): semihosting output and exit, the stack measure. */
#ifndef BIRTHSIM_MCU_RT_H
#define BIRTHSIM_MCU_RT_H
void bsm_write(const char *s);          /* a NUL-terminated string to the host's console */
void bsm_exit(int status);              /* stop; QEMU exits 0 for status 0, else 1 */
unsigned long bsm_stack_reserved(void); /* bytes the link reserves for the stack */
unsigned long bsm_stack_used(void);     /* bytes of it written since reset (painted stack) */
unsigned long bsm_clock(void);          /* SysTick's counter (counts down on the processor clock) */
unsigned long bsm_clock_elapsed(unsigned long from, unsigned long to);  /* counts from one reading to a later one
                                                                          (less than 2^24 apart) */
#endif
