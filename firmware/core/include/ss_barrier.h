/* Memory-ordering hooks for the ISR -> main loop handoff (ss_ring).
 *
 * SS_COMPILER_BARRIER keeps the compiler from moving memory accesses across it; on a single-core
 * Cortex-M4 that alone orders an ISR's stores as the interrupted main loop sees them.
 * SS_MEMORY_BARRIER adds the hardware barrier: DMB on ARMv7-M (what CMSIS __DMB() emits), a C11
 * sequentially consistent fence elsewhere (host threads in tests or the POSIX node).
 * A port may define either before including this header. */
#ifndef SS_BARRIER_H
#define SS_BARRIER_H

#ifndef SS_COMPILER_BARRIER
#define SS_COMPILER_BARRIER() __asm__ volatile("" ::: "memory")
#endif

#ifndef SS_MEMORY_BARRIER
#if defined(__ARM_ARCH_7EM__) || defined(__ARM_ARCH_7M__)
#define SS_MEMORY_BARRIER() __asm__ volatile("dmb 0xF" ::: "memory")
#else
#include <stdatomic.h>
#define SS_MEMORY_BARRIER() atomic_thread_fence(memory_order_seq_cst)
#endif
#endif

#endif /* SS_BARRIER_H */
