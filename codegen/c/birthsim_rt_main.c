/*
 * birthsim-rt: the hardware control loop in C, the I/O shell around birthsim_tick
 * (hand-written; copied into generated/ by codegen; built by `make rt` into build/bin/).
 *
 * Started and supervised by `python -m birthsim.loop --engine c` (src/birthsim/rt/engine_c.py),
 * which owns everything that is not the tick's period: the session with the rig (the UDP
 * socket bound, connect()-ed and the session file written by rt/rig_io.py UdpRig, exactly as
 * for the Python loop), the command channel and its token (rt/command.py), the tick log's
 * header and events (rt/ticklog.py) and the report.  The program inherits
 *
 *   fd 0        the setup, read once before the first tick (float64 little-endian, below);
 *   --udp-fd    the connected UDP socket of the session (the udp driver's);
 *   --ctl-fd    a SOCK_SEQPACKET socketpair end: the only way in for commands (the supervisor
 *               holds the other end; no one else can open it), and the way out for the
 *               tick's events, command results, status and the final report;
 *   --log-fd    BASE.bin of the tick log, opened by the supervisor (-1: no log).
 *
 * The rig is reached only through the driver interface of birthsim_rt_io.h (read a sample into
 * tick_in, write the set-points or the safe state, close).  `--driver NAME` chooses one of the
 * drivers compiled in (birthsim_rt_drivers.c; `--describe` lists them): `udp` (the default), the
 * UDP v2 driver (birthsim_rt_udp.c) on the session's socket; `example-daq`, the worked example's
 * DAQ driver on its simulated board (examples/rig_driver/, `--driver-arg` its setup file).  An
 * unknown name is refused in one line naming the known ones.  Another rig's I/O is another driver.
 *
 * One tick (period T, absolute deadlines: birthsim_rt_ticker, rt/timing.py Ticker):
 *   1. the driver's read: the newest valid sample into tick_in (UDP: every datagram waiting,
 *      judged by sender, form, HMAC tag and replay, as rt/rig_io.py UdpRig.read);
 *   2. at most one binary command (layout tick_cmd) from the supervisor: the tick never
 *      parses JSON;
 *   3. birthsim_tick: watchdog, supervisor, estimator, reference, controller, integrators;
 *   4. the driver's write: the set-points, or the safe state (UDP: the COMMAND datagram, CMD_SAFE);
 *   5. the log record (columns chosen by the supervisor: the setup's column map), flushed
 *      every flush_interval; the tick's events and a command's result to the supervisor, through
 *      the queue of OUTQ_SLOTS messages (below): none is dropped while the supervisor reads.
 * At the end (duration, `stop`, SIGINT, SIGTERM): state STOP, the safe state sent three times,
 * the log flushed, the report sent, exit 0.  `--describe` prints the names this program
 * fills (the shell's log values, the status fields) as JSON and exits.
 *
 * Setup (float64 values; sizes checked against this build's layouts):
 *   [SETUP_VERSION, rate_hz, duration (0: until stopped), rt_priority, spin, flush_interval, mlock,
 *    n_cfg, n_sense, n_p, n_vmap, n_cols, key[32] (one byte each), cfg[n_cfg] (tick_cfg),
 *    sense[n_sense], p[n_p], valve_map[n_vmap], columns[2 n_cols] (source, index)]
 * with column sources 0 (NaN), 1 (the shell's values, SHELL_NAMES), 2 (tick_in), 3 (tick_out).
 *
 * Messages on the control socket, float64 each, the first the type:
 *   to the program   CMD [2, id, tick_cmd...], STOP [3], STATUS [4, id]
 *   from it          READY [10, json...], TICK [11, k, t, now, id, n_events, tick_in, tick_out, events],
 *                    STATUS [12, id, STATUS_NAMES...], REPORT [13, json...] (json: UTF-8 text
 *                    after the first 8 bytes)
 */
#define _GNU_SOURCE
#include <errno.h>
#include <math.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/socket.h>
#include <unistd.h>

#include "birthsim_rt_posix.h"
#include "birthsim_rt_io.h"
#include "birthsim_rt_proto.h"
#include "birthsim_rt_udp.h"
#include "birthsim_tick.h"

#define SETUP_VERSION 1.0
#define SETUP_HEAD 12
#define MSG_CMD 2
#define MSG_STOP 3
#define MSG_STATUS 4
#define MSG_READY 10
#define MSG_TICK 11
#define MSG_STATUS_REPLY 12
#define MSG_REPORT 13
#define SRC_NAN 0
#define SRC_SHELL 1
#define SRC_IN 2
#define SRC_OUT 3
#define ROWS_BUFFERED 256      /* log records between two writes (ticklog.Writer's capacity) */
/* The queue of messages to the supervisor ("no lost event", docs/realtime.md): every message of a tick
 * (its events, a command's result, a status reply) is queued and sent without waiting; what the
 * socketpair cannot take now is sent on the next ticks, in order.  OUTQ_SLOTS slots of the largest
 * message (a tick message with BIRTHSIM_TICK_EVENTS_MAX events: 319 doubles, 2.5 kB, in this build):
 * 1.3 MB, touched before mlockall.  A tick reads a control message only while OUTQ_RESERVE
 * slots are free (one tick adds at most three: its tick message, a status reply, the periodic status),
 * so a supervisor that does not keep up stops the commands, never loses their results.  The periodic
 * status (telemetry) is skipped, and counted, while the queue is above its reserve; only ticks with
 * events and no command can fill the reserve, and a message that finds the queue full is counted in
 * messages_lost (a supervisor that has stopped reading for OUTQ_SLOTS such ticks). */
#define OUTQ_SLOTS 512
#define OUTQ_RESERVE 4
#define STATUS_INTERVAL 1.0    /* s between the status messages to the supervisor (its rx_dropped events) */
#define N_STATES 4             /* WAIT RUN SAFE STOP: layout LOOP_STATES */
#define N_FAULT_BITS 32

/* the shell's values of a log record (column source SRC_SHELL), in this order */
static const char *const SHELL_NAMES[] = {
    "t", "k", "lateness", "period", "compute", "busy", "n_cmd", "cmd_time", "n_faults", "n_pkt_err",
    "rx_seq", "t_rig", "rx_age", "age_bound", "tracker_seq", "tracker_age", "rig_flags", "mono",
    "V_p1", "V_n1", "V_p2", "V_n2", "x_m", "y_m"};
enum {
    SH_T, SH_K, SH_LATENESS, SH_PERIOD, SH_COMPUTE, SH_BUSY, SH_N_CMD, SH_CMD_TIME, SH_N_FAULTS, SH_N_PKT_ERR,
    SH_RX_SEQ, SH_T_RIG, SH_RX_AGE, SH_AGE_BOUND, SH_TRACKER_SEQ, SH_TRACKER_AGE, SH_RIG_FLAGS, SH_MONO,
    SH_V, SH_POSE = SH_V + 4, SH_N = SH_POSE + 2};

/* the status message's values, in this order (after the type and the request id) */
static const char *const STATUS_NAMES[] = {
    "k", "overruns", "missed_deadlines", "late_over_period", "rx", "tx", "drop_peer", "drop_auth", "drop_replay",
    "pkt_short", "pkt_magic", "pkt_version", "pkt_type", "pkt_length", "pkt_truncated", "pkt_oversize", "pkt_crc",
    "socket_errors", "rows_written", "messages_lost", "state", "active", "latched", "queued", "queue_peak",
    "cmd_held", "status_skipped", "F_hat_x", "F_hat_y"};
#define STATUS_N ((int)(sizeof STATUS_NAMES / sizeof STATUS_NAMES[0]))

static volatile sig_atomic_t stop_signal = 0;

static void on_signal(int sig) { stop_signal = sig; }

typedef struct {
    /* settings */
    double rate, T, duration, spin, flush_interval;
    int priority, lock;
    uint8_t key[BIRTHSIM_RT_KEY];
    double *cfg_loop, *sense, *p, *vmap;
    long n_vmap;
    int n_cols;
    int *col_src, *col_idx;
    int udp, ctl, logfd;
    /* the tick */
    birthsim_tick_cfg cfg;
    birthsim_tick_state *st;
    double in[BIRTHSIM_TICK_IN_N], cmd[BIRTHSIM_TICK_CMD_N], out[BIRTHSIM_TICK_OUT_N];
    double events[BIRTHSIM_TICK_EVENTS_MAX * BIRTHSIM_TICK_EVENT_N];
    double shell[SH_N];
    /* the rig, through its driver (--driver: birthsim_rt_drivers.c) */
    const birthsim_rt_driver *driver;
    const char *driver_arg;
    birthsim_rt_io io;
    double last[BIRTHSIM_TICK_IN_N];   /* tick_in of the newest sample read (the shell's log values) */
    int have_last;
    /* counters */
    long long fault_counts[N_FAULT_BITS], state_ticks[N_STATES], n_faults, n_pkt_err, messages_lost, rows_written, rows_lost;
    double first_fault_t;
    /* log buffer */
    double *rows;
    int n_rows;
    double last_flush;
    /* the queue of messages to the supervisor (OUTQ_SLOTS slots of q_words doubles) */
    double *q;
    size_t *q_len, q_words;
    int q_head, q_count, q_peak, peer_gone;
    long long cmd_held, status_skipped;
    /* timing */
    birthsim_rt_stat lateness, jitter, compute, busy, flush, commands;
    birthsim_rt_ticker tk;
} loop_t;

static void die(const char *msg)
{
    fprintf(stderr, "birthsim-rt: error: %s\n", msg);
    exit(2);
}

static int read_all(int fd, void *buf, size_t n)
{
    uint8_t *p = buf;
    while (n > 0) {
        ssize_t r = read(fd, p, n);
        if (r < 0 && errno == EINTR)
            continue;
        if (r <= 0)
            return 0;
        p += r;
        n -= (size_t)r;
    }
    return 1;
}

static double *read_doubles(int fd, long n, const char *what)
{
    double *v = calloc((size_t)(n > 0 ? n : 1), sizeof *v);
    char msg[160];
    if (v == NULL || !read_all(fd, v, (size_t)n * sizeof *v)) {
        snprintf(msg, sizeof msg, "setup: cannot read %s (%ld values)", what, n);
        die(msg);
    }
    return v;
}

static void expect_size(const char *what, double got, long want)
{
    char msg[200];
    if (got != (double)want) {
        snprintf(msg, sizeof msg, "setup: %s has %g values, this build's layout %ld (rebuild: make rt)", what, got,
                 want);
        die(msg);
    }
}

static void read_setup(loop_t *L)
{
    double h[SETUP_HEAD], *key, *cols;
    int i;
    if (!read_all(0, h, sizeof h))
        die("setup: no setup on standard input (this program is started by python -m birthsim.loop --engine c)");
    if (h[0] != SETUP_VERSION)
        die("setup: version mismatch with the supervisor (rebuild: make rt)");
    L->rate = h[1];
    L->duration = h[2];
    L->priority = (int)h[3];
    L->spin = h[4];
    L->flush_interval = h[5];
    L->lock = h[6] != 0.0;
    if (!(L->rate >= 100.0 && L->rate <= 20000.0) || !(L->duration >= 0.0) || !(L->spin >= 0.0) ||
        !(L->spin < 1.0 / L->rate) || L->priority < 0 || L->priority > 99 || !(L->flush_interval >= 0.0))
        die("setup: a setting outside its bounds (the supervisor checks them: rt/config.py)");
    L->T = 1.0 / L->rate;
    expect_size("tick_cfg", h[7], BIRTHSIM_TICK_CFG_N);
    expect_size("sense", h[8], BIRTHSIM_SENSE_N);
    expect_size("p", h[9], BIRTHSIM_P_N);
    if (!(h[10] >= 1.0 && h[10] < 1e8) || !(h[11] >= 1.0 && h[11] <= 4096.0))
        die("setup: malformed sizes of the valve map or the column map");
    L->n_vmap = (long)h[10];
    L->n_cols = (int)h[11];
    key = read_doubles(0, BIRTHSIM_RT_KEY, "the session key");
    for (i = 0; i < BIRTHSIM_RT_KEY; i++)
        L->key[i] = (uint8_t)key[i];
    free(key);
    L->cfg_loop = read_doubles(0, BIRTHSIM_TICK_CFG_N, "tick_cfg");
    L->sense = read_doubles(0, BIRTHSIM_SENSE_N, "sense");
    L->p = read_doubles(0, BIRTHSIM_P_N, "p");
    L->vmap = read_doubles(0, L->n_vmap, "the valve map");
    cols = read_doubles(0, 2L * L->n_cols, "the column map");
    L->col_src = calloc((size_t)L->n_cols, sizeof(int));
    L->col_idx = calloc((size_t)L->n_cols, sizeof(int));
    if (L->col_src == NULL || L->col_idx == NULL)
        die("out of memory");
    for (i = 0; i < L->n_cols; i++) {
        int src = (int)cols[2 * i], idx = (int)cols[2 * i + 1];
        int n = src == SRC_SHELL ? SH_N : src == SRC_IN ? BIRTHSIM_TICK_IN_N : src == SRC_OUT ? BIRTHSIM_TICK_OUT_N : 1;
        if (src < SRC_NAN || src > SRC_OUT || idx < 0 || idx >= n)
            die("setup: a column map entry outside the vectors of this build");
        L->col_src[i] = src;
        L->col_idx[i] = idx;
    }
    free(cols);
}

static int int_arg(const char *name, const char *text)
{
    char *end;
    long v = strtol(text, &end, 10);
    char msg[120];
    if (*text == '\0' || *end != '\0' || v < -1 || v > 65535) {
        snprintf(msg, sizeof msg, "%s %s: expected a file descriptor", name, text);
        die(msg);
    }
    return (int)v;
}

/* --driver NAME: the compiled-in driver of that name; an unknown one is refused in one line naming the known */
static const birthsim_rt_driver *find_driver(const char *name)
{
    char msg[400];
    size_t n;
    int i;
    for (i = 0; i < birthsim_rt_n_drivers; i++)
        if (!strcmp(birthsim_rt_drivers[i].name, name))
            return &birthsim_rt_drivers[i];
    n = (size_t)snprintf(msg, sizeof msg, "--driver %.64s: unknown driver; this build has", name);
    for (i = 0; i < birthsim_rt_n_drivers && n < sizeof msg; i++)
        n += (size_t)snprintf(msg + n, sizeof msg - n, "%s %s", i ? "," : "", birthsim_rt_drivers[i].name);
    die(msg);
    return NULL;
}

static void describe(void)
{
    int i;
    printf("{\"setup_version\": %g, \"tick_cfg_n\": %d, \"sense_n\": %d, \"p_n\": %d, \"tick_in_n\": %d, "
           "\"tick_out_n\": %d, \"tick_cmd_n\": %d, \"tick_event_n\": %d, \"events_max\": %d, \"shell\": [",
           SETUP_VERSION, BIRTHSIM_TICK_CFG_N, BIRTHSIM_SENSE_N, BIRTHSIM_P_N, BIRTHSIM_TICK_IN_N,
           BIRTHSIM_TICK_OUT_N, BIRTHSIM_TICK_CMD_N, BIRTHSIM_TICK_EVENT_N, BIRTHSIM_TICK_EVENTS_MAX);
    for (i = 0; i < SH_N; i++)
        printf("%s\"%s\"", i ? ", " : "", SHELL_NAMES[i]);
    printf("], \"status\": [");
    for (i = 0; i < STATUS_N; i++)
        printf("%s\"%s\"", i ? ", " : "", STATUS_NAMES[i]);
    printf("], \"drivers\": [");
    for (i = 0; i < birthsim_rt_n_drivers; i++)
        printf("%s\"%s\"", i ? ", " : "", birthsim_rt_drivers[i].name);
    printf("], \"hash\": \"%s\"}\n", BIRTHSIM_HASH);
}

/* Send what the queue holds, oldest first, as far as the socketpair takes it now (wait != 0: at the
 * end, until all is sent).  The supervisor gone (EPIPE): the rest is lost, counted, and the loop stops. */
static void q_flush(loop_t *L, int wait)
{
    while (L->q_count > 0) {
        int h = L->q_head;
        if (send(L->ctl, L->q + (size_t)h * L->q_words, L->q_len[h] * sizeof(double),
                 (wait ? 0 : MSG_DONTWAIT) | MSG_NOSIGNAL) < 0) {
            if (errno == EINTR && wait)
                continue;
            if (errno == EAGAIN || errno == EWOULDBLOCK || errno == ENOBUFS || errno == EINTR)
                return;
            L->messages_lost += L->q_count;
            L->q_count = 0;
            L->peer_gone = 1;
            return;
        }
        L->q_head = (h + 1) % OUTQ_SLOTS;
        L->q_count--;
    }
}

static int q_free(const loop_t *L) { return OUTQ_SLOTS - L->q_count; }

/* A message to the supervisor, queued, then as much of the queue sent as the socket takes without
 * waiting; a full queue loses it (counted, in the report and the status). */
static void send_msg(loop_t *L, const double *v, size_t n)
{
    int slot;
    if (L->q_count == OUTQ_SLOTS || n > L->q_words) {
        L->messages_lost++;
        return;
    }
    slot = (L->q_head + L->q_count) % OUTQ_SLOTS;
    memcpy(L->q + (size_t)slot * L->q_words, v, n * sizeof *v);
    L->q_len[slot] = n;
    if (++L->q_count > L->q_peak)
        L->q_peak = L->q_count;
    q_flush(L, 0);
}

static void send_text(loop_t *L, int type, const char *text)
{
    size_t n = strlen(text);
    size_t words = 1 + (n + 7) / 8;
    double *v = calloc(words, sizeof *v);
    if (v == NULL)
        return;
    v[0] = type;
    memcpy(v + 1, text, n);
    if (send(L->ctl, v, 8 + n, MSG_NOSIGNAL) < 0)          /* at the start and the end only: may wait */
        L->messages_lost++;
    free(v);
}

static void send_status(loop_t *L, double id)
{
    double v[2 + STATUS_N];
    int i = 0, j;
    v[i++] = MSG_STATUS_REPLY;
    v[i++] = id;
    v[i++] = (double)L->tk.k;
    v[i++] = (double)L->tk.overruns;
    v[i++] = (double)L->tk.missed;
    v[i++] = (double)L->tk.late_over_period;
    v[i++] = (double)L->io.stats->rx;
    v[i++] = (double)L->io.stats->tx;
    for (j = 0; j < 3; j++)
        v[i++] = (double)L->io.stats->dropped[j];
    for (j = BIRTHSIM_RT_E_SHORT; j <= BIRTHSIM_RT_E_CRC; j++)
        v[i++] = (double)L->io.stats->pkt[j];
    v[i++] = (double)L->io.stats->socket_errors;
    v[i++] = (double)L->rows_written;
    v[i++] = (double)L->messages_lost;
    v[i++] = L->out[BIRTHSIM_TICK_OUT_STATE];
    v[i++] = L->out[BIRTHSIM_TICK_OUT_ACTIVE];
    v[i++] = L->out[BIRTHSIM_TICK_OUT_LATCHED];
    v[i++] = L->q_count;
    v[i++] = L->q_peak;
    v[i++] = (double)L->cmd_held;
    v[i++] = (double)L->status_skipped;
    v[i++] = L->out[BIRTHSIM_TICK_OUT_F_HAT_X];     /* the force readout: the observer's F_hat (N) */
    v[i++] = L->out[BIRTHSIM_TICK_OUT_F_HAT_Y];
    send_msg(L, v, (size_t)i);
}

/* Step 1: the driver's read of the newest sample into tick_in. */
static void read_rig(loop_t *L, double now)
{
    int i;
    for (i = 0; i < BIRTHSIM_TICK_IN_N; i++)
        L->in[i] = NAN;
    L->in[BIRTHSIM_TICK_IN_NOW] = now;
    L->in[BIRTHSIM_TICK_IN_N_PKT_ERR] = 0;
    L->in[BIRTHSIM_TICK_IN_NEW_SAMPLE] = 0;
    L->io.read(L->io.ctx, now, L->in);
    L->n_pkt_err += (long long)L->in[BIRTHSIM_TICK_IN_N_PKT_ERR];
    if (L->in[BIRTHSIM_TICK_IN_NEW_SAMPLE] != 0.0) {
        memcpy(L->last, L->in, sizeof L->last);
        L->have_last = 1;
    }
}

/* Step 2: at most one message from the supervisor; returns the command's id (-1: no command). */
static double read_control(loop_t *L, int *stop)
{
    double v[2 + BIRTHSIM_TICK_CMD_N + 8];
    ssize_t n;
    if (q_free(L) < OUTQ_RESERVE) {     /* the supervisor is behind: no command until the queue drains */
        L->cmd_held++;
        return -1;
    }
    n = recv(L->ctl, v, sizeof v, MSG_DONTWAIT);
    if (n == 0) {                       /* the supervisor is gone: nobody left to stop us or log */
        *stop = 1;
        return -1;
    }
    if (n < (ssize_t)sizeof(double))
        return -1;
    if (v[0] == MSG_CMD && n == (ssize_t)((2 + BIRTHSIM_TICK_CMD_N) * sizeof(double))) {
        memcpy(L->cmd, v + 2, sizeof L->cmd);
        return v[1];
    }
    if (v[0] == MSG_STOP)
        *stop = 2;
    else if (v[0] == MSG_STATUS && n >= (ssize_t)(2 * sizeof(double)))
        send_status(L, v[1]);
    return -1;
}

/* Step 4: the driver's write of the set-points, or the safe state. */
static void send_command(loop_t *L, double now)
{
    L->io.write(L->io.ctx, now, L->out + BIRTHSIM_TICK_OUT_G_U, L->out[BIRTHSIM_TICK_OUT_RUN] == 0.0,
                (uint32_t)L->out[BIRTHSIM_TICK_OUT_STATE]);
}

static void send_safe(loop_t *L, double now, uint32_t state)
{
    int i;
    for (i = 0; i < 4; i++)
        L->out[BIRTHSIM_TICK_OUT_G_U + i] = L->cfg_loop[BIRTHSIM_TICK_CFG_U_SAFE];
    L->out[BIRTHSIM_TICK_OUT_RUN] = 0.0;
    L->out[BIRTHSIM_TICK_OUT_STATE] = state;
    send_command(L, now);
}

static void flush_log(loop_t *L, double now)
{
    size_t bytes = (size_t)L->n_rows * (size_t)L->n_cols * sizeof(double), done = 0;
    const uint8_t *p = (const uint8_t *)L->rows;
    while (done < bytes) {
        ssize_t w = write(L->logfd, p + done, bytes - done);
        if (w < 0 && errno == EINTR)
            continue;
        if (w <= 0) {                  /* the log's disk failed: the rows not written are counted, the loop goes on */
            L->rows_lost += L->n_rows - (long long)(done / ((size_t)L->n_cols * sizeof(double)));
            L->rows_written += (long long)(done / ((size_t)L->n_cols * sizeof(double)));
            L->n_rows = 0;
            L->last_flush = now;
            return;
        }
        done += (size_t)w;
    }
    L->rows_written += L->n_rows;
    L->n_rows = 0;
    L->last_flush = now;
}

static void tick_message(loop_t *L, long long k, double t, double now, double id)
{
    static double v[10 + BIRTHSIM_TICK_IN_N + BIRTHSIM_TICK_OUT_N + BIRTHSIM_TICK_EVENTS_MAX * BIRTHSIM_TICK_EVENT_N];
    int n_ev = (int)L->out[BIRTHSIM_TICK_OUT_N_EVENTS];
    size_t n = 0;
    if (n_ev < 0 || n_ev > BIRTHSIM_TICK_EVENTS_MAX)
        n_ev = 0;
    v[n++] = MSG_TICK;
    v[n++] = (double)k;
    v[n++] = t;
    v[n++] = now;
    v[n++] = id;
    v[n++] = n_ev;
    memcpy(v + n, L->io.stats->pkt_last, sizeof L->io.stats->pkt_last);
    n += 4;
    memcpy(v + n, L->in, sizeof L->in);
    n += BIRTHSIM_TICK_IN_N;
    memcpy(v + n, L->out, sizeof L->out);
    n += BIRTHSIM_TICK_OUT_N;
    memcpy(v + n, L->events, (size_t)n_ev * BIRTHSIM_TICK_EVENT_N * sizeof(double));
    n += (size_t)n_ev * BIRTHSIM_TICK_EVENT_N;
    send_msg(L, v, n);
}

static void count_faults(loop_t *L, double t)
{
    unsigned long rising = (unsigned long)L->out[BIRTHSIM_TICK_OUT_RISING];
    int b;
    for (b = 0; b < N_FAULT_BITS; b++)
        if (rising >> b & 1UL) {
            L->fault_counts[b]++;
            L->n_faults++;
            if (isnan(L->first_fault_t))
                L->first_fault_t = t;
        }
}

static void fill_row(loop_t *L)
{
    double *row;
    int i;
    if (L->logfd < 0)
        return;
    row = L->rows + (size_t)L->n_rows * (size_t)L->n_cols;
    for (i = 0; i < L->n_cols; i++) {
        int j = L->col_idx[i];
        switch (L->col_src[i]) {
        case SRC_SHELL: row[i] = L->shell[j]; break;
        case SRC_IN: row[i] = L->in[j]; break;
        case SRC_OUT: row[i] = L->out[j]; break;
        default: row[i] = NAN;
        }
    }
    L->n_rows++;
}

static void shell_values(loop_t *L, long long k, double t, double late, double now, double prev_start,
                         double compute, int n_cmd, double cmd_time)
{
    double *s = L->shell;
    int i;
    for (i = 0; i < SH_N; i++)
        s[i] = NAN;
    s[SH_T] = t;
    s[SH_K] = (double)k;
    s[SH_LATENESS] = late;
    s[SH_PERIOD] = isnan(prev_start) ? L->T : now - prev_start;
    s[SH_COMPUTE] = compute;
    s[SH_N_CMD] = n_cmd;
    s[SH_CMD_TIME] = cmd_time;
    s[SH_N_FAULTS] = (double)L->n_faults;
    s[SH_N_PKT_ERR] = (double)L->n_pkt_err;
    s[SH_MONO] = now;
    if (L->have_last) {
        const double *m = L->last;
        s[SH_RX_SEQ] = m[BIRTHSIM_TICK_IN_SEQ];
        s[SH_T_RIG] = m[BIRTHSIM_TICK_IN_T_RIG];
        s[SH_RX_AGE] = now - m[BIRTHSIM_TICK_IN_T_RX];
        s[SH_AGE_BOUND] = m[BIRTHSIM_TICK_IN_AGE_BOUND];
        s[SH_TRACKER_SEQ] = m[BIRTHSIM_TICK_IN_TRACKER_SEQ];
        s[SH_TRACKER_AGE] = m[BIRTHSIM_TICK_IN_TRACKER_AGE];
        s[SH_RIG_FLAGS] = m[BIRTHSIM_TICK_IN_RIG_FLAGS];
        for (i = 0; i < 4; i++)
            s[SH_V + i] = m[BIRTHSIM_TICK_IN_G_VOLTS + i];
        s[SH_POSE] = m[BIRTHSIM_TICK_IN_G_POSE];
        s[SH_POSE + 1] = m[BIRTHSIM_TICK_IN_G_POSE + 1];
    }
}

static void report(loop_t *L, const char *reason, const char *notes, int state_before, int final_state)
{
    char *text;
    size_t size;
    int shown = 0;
    FILE *f = open_memstream(&text, &size);
    int i;
    if (f == NULL)
        return;
    fprintf(f, "{\"kind\": \"loop\", \"engine\": \"c\", \"driver\": \"%s\", \"io\": \"%s\", \"stop_reason\": \"%s\", "
               "\"ticks\": %lld, \"duration_s\": %.9g, "
               "\"timing\": {\"period_us\": %.9g, \"overruns\": %lld, \"missed_deadlines\": %lld, "
               "\"late_over_period\": %lld, \"lateness_us\": ",
            L->driver->name, L->io.name, reason, L->tk.k, (double)L->tk.k * L->T, L->T * 1e6, L->tk.overruns, L->tk.missed, L->tk.late_over_period);
    birthsim_rt_stat_json(&L->lateness, f);
    fputs(", \"period_jitter_us\": ", f);
    birthsim_rt_stat_json(&L->jitter, f);
    fputs(", \"compute_us\": ", f);
    birthsim_rt_stat_json(&L->compute, f);
    fputs(", \"busy_us\": ", f);
    birthsim_rt_stat_json(&L->busy, f);
    fputs(", \"log_flush_us\": ", f);
    birthsim_rt_stat_json(&L->flush, f);
    fputs(", \"commands_us\": ", f);
    birthsim_rt_stat_json(&L->commands, f);
    fputs("}, \"fault_counts_by_bit\": [", f);
    for (i = 0; i < N_FAULT_BITS; i++)
        fprintf(f, "%s%lld", i ? ", " : "", L->fault_counts[i]);
    fputs("], \"first_fault_t\": ", f);
    if (isnan(L->first_fault_t))
        fputs("null", f);
    else
        fprintf(f, "%.9g", L->first_fault_t);
    fputs(", \"packet_errors\": {", f);
    for (i = BIRTHSIM_RT_E_SHORT; i <= BIRTHSIM_RT_E_CRC; i++)
        if (L->io.stats->pkt[i])
            fprintf(f, "%s\"%s\": %lld", shown++ ? ", " : "", birthsim_rt_error_name(i), L->io.stats->pkt[i]);
    fprintf(f, "}, \"rx_dropped\": {\"peer\": %lld, \"auth\": %lld, \"replay\": %lld}, \"state_ticks_by_code\": [",
            L->io.stats->dropped[0], L->io.stats->dropped[1], L->io.stats->dropped[2]);
    for (i = 0; i < N_STATES; i++)
        fprintf(f, "%s%lld", i ? ", " : "", L->state_ticks[i]);
    fprintf(f, "], \"state_before_stop_code\": %d, \"final_state_code\": %d, \"realtime\": [%s], \"rx_tx\": {\"rx\": %lld, \"tx\": %lld, "
               "\"socket_errors\": %lld}, \"rows_written\": %lld, \"rows_lost\": %lld, \"messages_lost\": %lld, \"message_queue\": "
               "{\"slots\": %d, \"reserve\": %d, \"peak\": %d, \"cmd_held_ticks\": %lld, \"status_skipped\": %lld}}",
            state_before, final_state, notes, L->io.stats->rx, L->io.stats->tx, L->io.stats->socket_errors, L->rows_written,
            L->rows_lost, L->messages_lost, OUTQ_SLOTS, OUTQ_RESERVE, L->q_peak, L->cmd_held, L->status_skipped);
    fclose(f);
    send_text(L, MSG_REPORT, text);
    free(text);
}

int main(int argc, char **argv)
{
    static loop_t loop;
    loop_t *L = &loop;
    char notes[512], ready[700];
    double prev_start = NAN, next_status;
    const char *reason = "duration";
    struct sigaction sa;
    int i, stop = 0, final_state = 0, before;
    L->udp = L->ctl = L->logfd = -1;
    L->driver = &birthsim_rt_drivers[0];
    for (i = 1; i < argc; i++) {
        if (!strcmp(argv[i], "--describe")) {
            describe();
            return 0;
        } else if (i + 1 < argc && !strcmp(argv[i], "--udp-fd"))
            L->udp = int_arg("--udp-fd", argv[++i]);
        else if (i + 1 < argc && !strcmp(argv[i], "--ctl-fd"))
            L->ctl = int_arg("--ctl-fd", argv[++i]);
        else if (i + 1 < argc && !strcmp(argv[i], "--log-fd"))
            L->logfd = int_arg("--log-fd", argv[++i]);
        else if (i + 1 < argc && !strcmp(argv[i], "--driver"))
            L->driver = find_driver(argv[++i]);
        else if (i + 1 < argc && !strcmp(argv[i], "--driver-arg"))
            L->driver_arg = argv[++i];
        else {
            fprintf(stderr, "usage: %s [--driver NAME [--driver-arg TEXT]] [--udp-fd N] --ctl-fd N [--log-fd N] < setup"
                            "  |  %s --describe\n(started by python -m birthsim.loop --engine c)\n", argv[0], argv[0]);
            return 2;
        }
    }
    if ((L->udp < 0 && L->driver == &birthsim_rt_drivers[0]) || L->ctl < 0)
        die("--udp-fd and --ctl-fd are required (python -m birthsim.loop --engine c starts this program)");
    read_setup(L);
    {
        birthsim_rt_driver_args da;
        char err[300];
        da.udp_fd = L->udp;
        da.key = L->key;
        da.arg = L->driver_arg;
        da.tick_cfg = L->cfg_loop;
        if (L->driver->open(&da, &L->io, err, sizeof err) != 0)
            die(err);
    }
    L->cfg.loop = L->cfg_loop;
    L->cfg.sense = L->sense;
    L->cfg.p = L->p;
    L->cfg.valve_map = L->vmap;
    L->st = aligned_alloc(sizeof(double) * 2, ((size_t)birthsim_tick_state_size() + 15) / 16 * 16);
    L->rows = calloc((size_t)ROWS_BUFFERED * (size_t)L->n_cols, sizeof(double));
    L->q_words = 10 + BIRTHSIM_TICK_IN_N + BIRTHSIM_TICK_OUT_N + BIRTHSIM_TICK_EVENTS_MAX * BIRTHSIM_TICK_EVENT_N;
    if (L->q_words < 2 + (size_t)STATUS_N)
        L->q_words = 2 + (size_t)STATUS_N;
    L->q = calloc((size_t)OUTQ_SLOTS * L->q_words, sizeof(double));
    L->q_len = calloc(OUTQ_SLOTS, sizeof(size_t));
    if (L->st == NULL || L->rows == NULL || L->q == NULL || L->q_len == NULL || !birthsim_rt_stat_init(&L->lateness) || !birthsim_rt_stat_init(&L->jitter) ||
        !birthsim_rt_stat_init(&L->compute) || !birthsim_rt_stat_init(&L->busy) || !birthsim_rt_stat_init(&L->flush) ||
        !birthsim_rt_stat_init(&L->commands))
        die("out of memory");
    if (birthsim_tick_init(&L->cfg, L->st) != 0)
        die("birthsim_tick_init refused the configuration (controller id, period or path_points)");
    L->first_fault_t = NAN;
    memset(&sa, 0, sizeof sa);
    sa.sa_handler = on_signal;
    sigemptyset(&sa.sa_mask);
    sigaction(SIGINT, &sa, NULL);
    sigaction(SIGTERM, &sa, NULL);
    signal(SIGPIPE, SIG_IGN);
    /* every page touched before the lock, then the scheduler and the lock (where permitted) */
    memset(L->rows, 0, (size_t)ROWS_BUFFERED * (size_t)L->n_cols * sizeof(double));
    memset(L->q, 0, (size_t)OUTQ_SLOTS * L->q_words * sizeof(double));
    birthsim_rt_setup(L->priority, L->lock, notes, sizeof notes);
    snprintf(ready, sizeof ready, "{\"realtime\": [%s], \"pid\": %ld}", notes, (long)getpid());
    send_text(L, MSG_READY, ready);
    L->last_flush = birthsim_rt_now();
    next_status = L->last_flush + STATUS_INTERVAL;
    birthsim_rt_ticker_start(&L->tk, L->T, L->spin);
    for (;;) {
        int64_t d;
        double late, now, t, id = -1, t_cmd0, t_cmd1, t_read, t_ctl, busy;
        long long k = birthsim_rt_ticker_next(&L->tk, &d, &late);
        if (stop_signal || stop || (L->duration > 0.0 && (double)k * L->T >= L->duration - 1e-12))
            break;
        now = birthsim_rt_now();
        t = (double)k * L->T;
        read_rig(L, now);
        t_read = birthsim_rt_now();
        L->in[BIRTHSIM_TICK_IN_K] = (double)k;
        L->in[BIRTHSIM_TICK_IN_T] = t;
        t_cmd0 = birthsim_rt_now();
        id = read_control(L, &stop);
        t_cmd1 = birthsim_rt_now();
        birthsim_tick(&L->cfg, L->st, L->in, id >= 0 ? L->cmd : NULL, L->out, L->events);
        t_ctl = birthsim_rt_now();
        send_command(L, now);
        count_faults(L, t);
        final_state = (int)L->out[BIRTHSIM_TICK_OUT_STATE];
        if (final_state >= 0 && final_state < N_STATES)
            L->state_ticks[final_state]++;
        if (id >= 0 || L->out[BIRTHSIM_TICK_OUT_N_EVENTS] > 0)
            tick_message(L, k, t, now, id);
        if (id >= 0)
            birthsim_rt_stat_add(&L->commands, t_cmd1 - t_cmd0);
        shell_values(L, k, t, late, now, prev_start, t_ctl - t_read, id >= 0, id >= 0 ? t_cmd1 - t_cmd0 : 0.0);
        busy = birthsim_rt_now() - 1e-9 * (double)d;
        L->shell[SH_BUSY] = busy;
        fill_row(L);
        if (!isnan(prev_start))
            birthsim_rt_stat_add(&L->jitter, fabs(now - prev_start - L->T));
        prev_start = now;
        birthsim_rt_stat_add(&L->lateness, late);
        birthsim_rt_stat_add(&L->compute, t_ctl - t_read);
        birthsim_rt_stat_add(&L->busy, busy);
        if (L->logfd >= 0 && (L->n_rows == ROWS_BUFFERED || now - L->last_flush >= L->flush_interval)) {
            double f0 = birthsim_rt_now();
            flush_log(L, now);
            birthsim_rt_stat_add(&L->flush, birthsim_rt_now() - f0);
        }
        if (now >= next_status) {
            if (q_free(L) > OUTQ_RESERVE)     /* telemetry: skipped (counted) while the queue is behind */
                send_status(L, -1);
            else
                L->status_skipped++;
            next_status = now + STATUS_INTERVAL;
        }
        q_flush(L, 0);                        /* what waits in the queue from earlier ticks */
        if (L->peer_gone)
            stop = 1;
    }
    if (stop_signal)
        reason = stop_signal == SIGINT ? "SIGINT" : "SIGTERM";
    else if (stop == 2)
        reason = "stop command";
    else if (stop == 1)
        reason = "supervisor gone";
    before = birthsim_tick_stop(L->st);
    final_state = N_STATES - 1;               /* STOP */
    for (i = 0; i < 3; i++)                   /* UDP: say it more than once */
        send_safe(L, birthsim_rt_now(), (uint32_t)final_state);
    if (L->logfd >= 0)
        flush_log(L, birthsim_rt_now());
    send_status(L, -1);
    q_flush(L, 1);                            /* the end: every queued message before the report */
    report(L, reason, notes, before, final_state);
    L->io.close(L->io.ctx);
    return 0;
}
