/* Reset handler and vector table of the bare-metal test image (Cortex-M4F, mps2-an386).
 * The FPU is off after reset: CP10/CP11 are granted full access in CPACR before any
 * float instruction runs, as every Cortex-M4F firmware must. newlib's semihosting
 * handles (rdimon) are opened before main; exit() reports main's status to QEMU. */
#include <stdint.h>
#include <stdlib.h>

extern uint32_t _data_load, _data_start, _data_end, _bss_start, _bss_end, _stack_top;
extern void __libc_init_array(void);
extern void initialise_monitor_handles(void);
int main(void);
void qa_reset_handler(void);
void _init(void);
void _fini(void);

/* crti/crtn are left out with the start files: nothing to run before the init arrays */
void _init(void) { }
void _fini(void) { }

#define QA_SCB_CPACR (*(volatile uint32_t *)0xE000ED88u)

static void qa_fault_handler(void)
{
    exit(99); /* HardFault, MemManage, BusFault, UsageFault: fail the run, never hang */
}

/* initial SP, reset, NMI, HardFault, MemManage, BusFault, UsageFault */
__attribute__((section(".vectors"), used))
static const uintptr_t qa_vectors[16] = {
    (uintptr_t)&_stack_top, (uintptr_t)qa_reset_handler, (uintptr_t)qa_fault_handler,
    (uintptr_t)qa_fault_handler, (uintptr_t)qa_fault_handler, (uintptr_t)qa_fault_handler,
    (uintptr_t)qa_fault_handler,
};

void qa_reset_handler(void)
{
    uint32_t *src = &_data_load, *dst;
    QA_SCB_CPACR |= (0xFu << 20);                 /* CP10, CP11: full access */
    __asm volatile ("dsb\n\tisb" ::: "memory");
    for (dst = &_data_start; dst < &_data_end;) *dst++ = *src++;
    for (dst = &_bss_start; dst < &_bss_end;) *dst++ = 0;
    initialise_monitor_handles();
    __libc_init_array();
    exit(main());
}
