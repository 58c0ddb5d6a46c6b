/*
 * birthsim real-time loop, the POSIX part: the clock, the ticker, real-time setup and timing
 * statistics (hand-written; copied into generated/ by codegen; compiled into the programs
 * birthsim-rt and birthsim-timer-floor only, never into the library, which stays pure C99 for
 * an I/O board's firmware).  The Python twins are in src/birthsim/rt/timing.py:
 *
 *   - birthsim_rt_ticker: absolute deadlines t0 + k T on CLOCK_MONOTONIC (the clock of
 *     Python's time.monotonic on Linux), released by clock_nanosleep(TIMER_ABSTIME), with an
 *     optional busy-wait of `spin` s before each deadline (timing.MonotonicClock).  Overruns
 *     exactly as timing.Ticker: a tick whose work ends after the next deadline is an overrun;
 *     if that deadline passed less than half a period ago the next tick starts at once, else
 *     the ticker skips to the next deadline in the future and counts the deadlines missed, so a
 *     stall never gives a burst of catch-up ticks and k T stays the tick's time;
 *   - birthsim_rt_setup: timer slack 1 ns (prctl), SCHED_FIFO at a priority and mlockall
 *     where permitted (timing.setup_realtime), reporting what was granted, never failing;
 *   - birthsim_rt_stat: percentiles with 1 us bins up to 100 ms and the exact maximum
 *     (timing.Stat).
 */
#ifndef BIRTHSIM_RT_POSIX_H
#define BIRTHSIM_RT_POSIX_H

#include <stdint.h>
#include <stdio.h>

/* seconds on CLOCK_MONOTONIC */
double birthsim_rt_now(void);
int64_t birthsim_rt_now_ns(void);

typedef struct {
    int64_t T;                 /* ns, the period */
    int64_t t0;                /* ns, the deadline of tick 0 */
    int64_t spin;              /* ns of busy-wait before a deadline (0: sleep only) */
    long long k;               /* index of the last tick released (-1: none yet) */
    long long overruns;        /* ticks whose work ended after the next deadline */
    long long missed;          /* deadlines skipped (no tick ran for them) */
    long long late_over_period;/* ticks released more than one period after their deadline */
} birthsim_rt_ticker;

void birthsim_rt_ticker_start(birthsim_rt_ticker *t, double period, double spin);
/* Wait for the next deadline: its index k, the deadline (ns) and the lateness of the start (s). */
long long birthsim_rt_ticker_next(birthsim_rt_ticker *t, int64_t *deadline, double *late);

/* Timer slack, SCHED_FIFO at `priority` (if > 0) and mlockall (if `lock`); the notes of what was
 * granted or refused go into notes (a JSON array's items, quoted, comma-separated). */
void birthsim_rt_setup(int priority, int lock, char *notes, size_t size);

#define BIRTHSIM_RT_STAT_BIN 1e-6       /* s, histogram resolution (timing.Stat.BIN) */
#define BIRTHSIM_RT_STAT_BINS 100000    /* 0 .. 100 ms; beyond goes to the last bin (the max is exact) */

typedef struct {
    int64_t *counts;           /* BIRTHSIM_RT_STAT_BINS, allocated once by birthsim_rt_stat_init */
    long long n;
    double max, sum;
} birthsim_rt_stat;

int birthsim_rt_stat_init(birthsim_rt_stat *s);
void birthsim_rt_stat_free(birthsim_rt_stat *s);
void birthsim_rt_stat_add(birthsim_rt_stat *s, double x);
double birthsim_rt_stat_percentile(const birthsim_rt_stat *s, double q);
/* {"n": .., "p50": .., "p90": .., "p99": .., "p99.9": .., "max": .., "mean": ..} in us, as Stat.summary */
void birthsim_rt_stat_json(const birthsim_rt_stat *s, FILE *f);

#endif
