/*
 * birthsim real-time loop, the POSIX part: clock, ticker, real-time setup, statistics.
 * See birthsim_rt_posix.h.
 */
#define _GNU_SOURCE
#include <errno.h>
#include <math.h>
#include <sched.h>
#include <stdlib.h>
#include <string.h>
#include <sys/mman.h>
#include <sys/prctl.h>
#include <time.h>

#include "birthsim_rt_posix.h"

#define NS 1000000000LL

int64_t birthsim_rt_now_ns(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (int64_t)ts.tv_sec * NS + ts.tv_nsec;
}

double birthsim_rt_now(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

static void sleep_until_ns(int64_t t)
{
    struct timespec ts;
    ts.tv_sec = (time_t)(t / NS);
    ts.tv_nsec = (long)(t % NS);
    while (clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &ts, NULL) == EINTR)
        ;                       /* a signal: sleep on to the same absolute deadline */
}

void birthsim_rt_ticker_start(birthsim_rt_ticker *t, double period, double spin)
{
    memset(t, 0, sizeof *t);
    t->T = (int64_t)llround(period * 1e9);
    t->spin = (int64_t)llround(spin * 1e9);
    t->t0 = birthsim_rt_now_ns();
    t->k = -1;
}

long long birthsim_rt_ticker_next(birthsim_rt_ticker *t, int64_t *deadline, double *late)
{
    long long k = t->k + 1;
    int64_t d = t->t0 + k * t->T;
    int64_t now = birthsim_rt_now_ns(), start;
    if (t->k >= 0 && now > d) {
        t->overruns++;
        if (2 * (now - d) >= t->T) {           /* half a period or more late: skip, no burst */
            long long k_new = (now - t->t0) / t->T + 1;
            t->missed += k_new - k;
            k = k_new;
            d = t->t0 + k * t->T;
        }
    }
    if (now < d) {
        if (t->spin > 0) {
            if (d - t->spin > now)
                sleep_until_ns(d - t->spin);
            while (birthsim_rt_now_ns() < d)
                ;
        } else {
            sleep_until_ns(d);
        }
    }
    start = birthsim_rt_now_ns();
    t->k = k;
    if (start - d > t->T)
        t->late_over_period++;
    *deadline = d;
    *late = 1e-9 * (double)(start - d);
    return k;
}

static void note(char *notes, size_t size, const char *text)
{
    size_t used = strlen(notes);
    if (used + strlen(text) + 4 < size)
        snprintf(notes + used, size - used, "%s\"%s\"", used ? ", " : "", text);
}

void birthsim_rt_setup(int priority, int lock, char *notes, size_t size)
{
    char buf[160];
    notes[0] = '\0';
    if (prctl(PR_SET_TIMERSLACK, 1UL, 0UL, 0UL, 0UL) == 0)
        note(notes, size, "timer slack 1 ns");
    else
        note(notes, size, "timer slack unchanged");
    if (priority > 0) {
        struct sched_param sp;
        memset(&sp, 0, sizeof sp);
        sp.sched_priority = priority;
        if (sched_setscheduler(0, SCHED_FIFO, &sp) == 0)
            snprintf(buf, sizeof buf, "SCHED_FIFO priority %d", priority);
        else
            snprintf(buf, sizeof buf, "SCHED_FIFO refused (%s); running under the default scheduler",
                     strerror(errno));
        note(notes, size, buf);
    } else {
        note(notes, size, "default scheduler (rt_priority = 0)");
    }
    if (lock) {
        if (mlockall(MCL_CURRENT | MCL_FUTURE) == 0)
            note(notes, size, "memory locked (mlockall)");
        else {
            snprintf(buf, sizeof buf, "mlockall refused (%s)", strerror(errno));
            note(notes, size, buf);
        }
    }
}

int birthsim_rt_stat_init(birthsim_rt_stat *s)
{
    memset(s, 0, sizeof *s);
    s->counts = calloc(BIRTHSIM_RT_STAT_BINS, sizeof *s->counts);
    return s->counts != NULL;
}

void birthsim_rt_stat_free(birthsim_rt_stat *s)
{
    free(s->counts);
    s->counts = NULL;
}

void birthsim_rt_stat_add(birthsim_rt_stat *s, double x)
{
    long i;
    if (!(x >= 0.0))            /* NaN or negative (a clock quirk): counted as 0, as timing.Stat */
        x = 0.0;
    i = x / BIRTHSIM_RT_STAT_BIN < BIRTHSIM_RT_STAT_BINS ? (long)(x / BIRTHSIM_RT_STAT_BIN) : BIRTHSIM_RT_STAT_BINS - 1;
    s->counts[i]++;
    s->n++;
    s->sum += x;
    if (x > s->max)
        s->max = x;
}

double birthsim_rt_stat_percentile(const birthsim_rt_stat *s, double q)
{
    double want = q / 100.0 * (double)s->n, v;
    long long c = 0;
    long i;
    if (s->n == 0)
        return NAN;
    for (i = 0; i < BIRTHSIM_RT_STAT_BINS - 1; i++) {   /* the first bin whose cumulative count reaches q */
        c += s->counts[i];
        if ((double)c >= want)
            break;
    }
    v = (double)(i + 1) * BIRTHSIM_RT_STAT_BIN;
    return v < s->max ? v : s->max;
}

static void num(FILE *f, const char *name, double x, int last)
{
    if (isfinite(x))
        fprintf(f, "\"%s\": %.1f%s", name, round(x * 10.0) / 10.0, last ? "" : ", ");
    else
        fprintf(f, "\"%s\": NaN%s", name, last ? "" : ", ");
}

void birthsim_rt_stat_json(const birthsim_rt_stat *s, FILE *f)
{
    fprintf(f, "{\"n\": %lld, ", s->n);
    num(f, "p50", birthsim_rt_stat_percentile(s, 50) * 1e6, 0);
    num(f, "p90", birthsim_rt_stat_percentile(s, 90) * 1e6, 0);
    num(f, "p99", birthsim_rt_stat_percentile(s, 99) * 1e6, 0);
    num(f, "p99.9", birthsim_rt_stat_percentile(s, 99.9) * 1e6, 0);
    num(f, "max", s->max * 1e6, 0);
    num(f, "mean", s->n ? s->sum / (double)s->n * 1e6 : NAN, 1);
    fputc('}', f);
}
