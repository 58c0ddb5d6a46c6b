/*
 * birthsim-timer-floor: the reference program of the real-time benchmark.  The ticker of the
 * C loop (birthsim_rt_posix.c: the same clock, sleep, spin, overrun rules and real-time setup)
 * releasing ticks that do no work, so that its lateness is what the machine's timer and
 * scheduler alone cost: the floor any loop on this machine sits on (benchmarks/rt_loop.py).
 *
 *   birthsim-timer-floor [--rate HZ] [--duration S] [--priority P] [--spin S] [--no-mlock]
 *
 * prints one JSON object on stdout: the settings, the real-time notes, overruns, missed
 * deadlines, ticks released more than a period late and the lateness statistics (us).
 */
#define _GNU_SOURCE
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "birthsim_rt_posix.h"

static double arg_double(const char *name, const char *text, double lo, double hi)
{
    char *end;
    double v = strtod(text, &end);
    if (*text == '\0' || *end != '\0' || !(v >= lo && v <= hi)) {
        fprintf(stderr, "error: %s %s is outside [%g, %g]\n", name, text, lo, hi);
        exit(2);
    }
    return v;
}

int main(int argc, char **argv)
{
    double rate = 1000.0, duration = 10.0, spin = 0.0, late;
    int priority = 10, lock = 1, i;
    long long n;
    int64_t d;
    char notes[512];
    birthsim_rt_ticker tk;
    birthsim_rt_stat st;
    for (i = 1; i < argc; i++) {
        if (!strcmp(argv[i], "--no-mlock"))
            lock = 0;
        else if (i + 1 < argc && !strcmp(argv[i], "--rate"))
            rate = arg_double("--rate", argv[++i], 100.0, 20000.0);
        else if (i + 1 < argc && !strcmp(argv[i], "--duration"))
            duration = arg_double("--duration", argv[++i], 0.01, 7 * 86400.0);
        else if (i + 1 < argc && !strcmp(argv[i], "--priority"))
            priority = (int)arg_double("--priority", argv[++i], 0, 99);
        else if (i + 1 < argc && !strcmp(argv[i], "--spin"))
            spin = arg_double("--spin", argv[++i], 0.0, 1e-3);
        else {
            fprintf(stderr, "usage: %s [--rate HZ] [--duration S] [--priority P] [--spin S] [--no-mlock]\n",
                    argv[0]);
            return 2;
        }
    }
    if (spin >= 1.0 / rate) {
        fprintf(stderr, "error: --spin %g s must be shorter than one period %g s\n", spin, 1.0 / rate);
        return 2;
    }
    if (!birthsim_rt_stat_init(&st)) {
        fprintf(stderr, "error: out of memory\n");
        return 1;
    }
    birthsim_rt_setup(priority, lock, notes, sizeof notes);
    n = (long long)(duration * rate + 0.5);
    birthsim_rt_ticker_start(&tk, 1.0 / rate, spin);
    for (;;) {
        long long k = birthsim_rt_ticker_next(&tk, &d, &late);
        if (k >= n)
            break;
        birthsim_rt_stat_add(&st, late);
    }
    printf("{\"kind\": \"timer-floor\", \"rate_hz\": %g, \"duration_s\": %g, \"spin_s\": %g, \"realtime\": [%s], "
           "\"ticks\": %lld, \"timing\": {\"period_us\": %g, \"overruns\": %lld, \"missed_deadlines\": %lld, "
           "\"late_over_period\": %lld, \"lateness_us\": ",
           rate, duration, spin, notes, st.n, 1e6 / rate, tk.overruns, tk.missed, tk.late_over_period);
    birthsim_rt_stat_json(&st, stdout);
    printf("}}\n");
    birthsim_rt_stat_free(&st);
    return 0;
}
