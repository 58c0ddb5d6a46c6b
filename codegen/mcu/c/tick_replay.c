/*
 * birthsim tick replay: the control tick (birthsim_tick.c: watchdog, supervisor, estimator,
 * reference, controller, clamps, integrators) on recorded calls of a host loop, on the
 * microcontroller (QEMU).  The calls are build/mcu/<variant>-tick/tick_data.c's: per call its
 * kind (TICK_CALL_TICK, _COMMAND, _FAULT), the time and fault kind, the tick_in and tick_cmd
 * vectors the host's loop passed; the configuration vectors (tick_cfg, sense, p) once.  Every
 * call's tick_out is printed as the hexadecimal bits of its doubles ("T k status h0 h1 ..."),
 * then "STATE bytes", "STACK used reserved" and "END status".
 */
#include <string.h>

#include "birthsim_gen.h"
#include "birthsim_sizes.h"
#include "birthsim_tick.h"
#include "birthsim_mcu_rt.h"
#include "birthsim_mcu_tick_data.h"

#define STATE_MAX 65536
static double state_buf[STATE_MAX / sizeof(double)];
static double out[BIRTHSIM_TICK_OUT_N], events[BIRTHSIM_TICK_EVENTS_MAX * BIRTHSIM_TICK_EVENT_N];
static const casadi_real no_map[1] = {0};   /* the controller reads its compiled-in map (birthsim_mcu_vmap.h) */
static char line[64 + 17 * BIRTHSIM_TICK_OUT_N];

static char *put_uint(char *s, unsigned long v) {
    char tmp[12];
    int n = 0;
    do tmp[n++] = (char)('0' + v % 10); while ((v /= 10) && n < 12);
    while (n) *s++ = tmp[--n];
    return s;
}

static char *put_hex(char *s, const double *x) {
    unsigned char b[sizeof(double)];
    int i;
    memcpy(b, x, sizeof b);
    for (i = (int)sizeof b - 1; i >= 0; --i) {
        *s++ = "0123456789abcdef"[b[i] >> 4];
        *s++ = "0123456789abcdef"[b[i] & 15];
    }
    return s;
}

int main(void) {
    birthsim_tick_cfg cfg;
    birthsim_tick_state *st = (birthsim_tick_state *)(void *)state_buf;
    int k, j, status = 0;
    unsigned long clk_sum = 0, clk_max = 0;
    char *s;
    cfg.loop = tick_cfg; cfg.sense = tick_sense; cfg.p = tick_p; cfg.valve_map = no_map;
    if (birthsim_tick_state_size() > (long)sizeof state_buf || birthsim_tick_init(&cfg, st)) {
        bsm_write("END 1\n");
        return 1;
    }
    bsm_write("BEGIN ");
    bsm_write(birthsim_mcu_map_info);
    bsm_write("\n");
    for (k = 0; k < tick_n; ++k) {
        const double *c = tick_calls[k];
        const double *in = c + TICK_CALL_IN, *cmd = c + TICK_CALL_CMD;
        unsigned long c0, dc;
        int rc;
        for (j = 0; j < BIRTHSIM_TICK_OUT_N; ++j) out[j] = 0;
        c0 = bsm_clock();   /* what a call leaves unwritten reads 0 */
        if (c[TICK_CALL_KIND] == TICK_CALL_TICK)
            rc = birthsim_tick(&cfg, st, in, cmd, out, events);
        else if (c[TICK_CALL_KIND] == TICK_CALL_COMMAND)
            rc = birthsim_tick_command(&cfg, st, cmd, c[TICK_CALL_T], out, events);
        else
            rc = birthsim_tick_fault(&cfg, st, (int)c[TICK_CALL_FAULT], c[TICK_CALL_T], out, events);
        dc = bsm_clock_elapsed(c0, bsm_clock());
        clk_sum += dc;
        if (dc > clk_max) clk_max = dc;
        s = line;
        *s++ = 'T';
        *s++ = ' ';
        s = put_uint(s, (unsigned long)k);
        *s++ = ' ';
        if (rc < 0) {
            *s++ = '-';
            status = 1;
        }
        s = put_uint(s, (unsigned long)(rc < 0 ? -rc : rc));
        for (j = 0; j < BIRTHSIM_TICK_OUT_N; ++j) {
            *s++ = ' ';
            s = put_hex(s, out + j);
        }
        *s++ = '\n';
        *s = 0;
        bsm_write(line);
    }
    s = line;
    memcpy(s, "STATE ", 6);
    s = put_uint(s + 6, (unsigned long)birthsim_tick_state_size());
    memcpy(s, "\nSTACK ", 7);
    s = put_uint(s + 7, bsm_stack_used());
    *s++ = ' ';
    s = put_uint(s, bsm_stack_reserved());
    memcpy(s, "\nCLOCK ", 7);
    s = put_uint(s + 7, clk_sum);
    *s++ = ' ';
    s = put_uint(s, clk_max);
    memcpy(s, "\nEND ", 5);
    s = put_uint(s + 5, (unsigned long)status);
    *s++ = '\n';
    *s = 0;
    bsm_write(line);
    return status;
}
