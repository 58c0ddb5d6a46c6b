/*
 * birthsim real-time loop: the UDP v2 driver of birthsim_rt_io.h (see birthsim_rt_udp.h).
 *
 * read: every datagram waiting on the socket (at most RX_PER_TICK): the sender must be the
 * session's peer (peer), the datagram well formed (short ... crc: packet faults, counted by kind)
 * and the key's (auth), newer than the last accepted (replay: birthsim_rt_seqguard);
 * peer/auth/replay are dropped and counted without a fault (rt/rig_io.py UdpRig.read).  The newest
 * valid one is the tick's sample, its age bounded by the echoed command's send time.
 * write: one COMMAND datagram (the set-points, or the safe state with CMD_SAFE), echoing the newest
 * sample's counter.
 */
#define _GNU_SOURCE
#include <errno.h>
#include <math.h>
#include <stdio.h>
#include <netinet/in.h>
#include <string.h>
#include <sys/socket.h>
#include <unistd.h>

#include "birthsim_rt_udp.h"

#define HISTORY BIRTHSIM_RT_UDP_HISTORY

static int same_peer(const birthsim_rt_udp *u, const struct sockaddr_storage *a, socklen_t n)
{
    const struct sockaddr_in *x = (const struct sockaddr_in *)a, *y = (const struct sockaddr_in *)&u->peer;
    if (n != u->peer_len || a->ss_family != u->peer.ss_family)
        return 0;
    if (a->ss_family == AF_INET)
        return x->sin_port == y->sin_port && x->sin_addr.s_addr == y->sin_addr.s_addr;
    return memcmp(a, &u->peer, n) == 0;
}

static int udp_read(void *ctx, double now, double *in)
{
    birthsim_rt_udp *u = ctx;
    birthsim_rt_io_stats *s = &u->stats;
    uint8_t buf[2048];
    birthsim_rt_sensor m, newest;
    int have = 0, n_err = 0, rc = 0, i;
    for (i = 0; i < BIRTHSIM_RT_UDP_RX_PER_TICK; i++) {
        struct sockaddr_storage from;
        socklen_t from_len = sizeof from;
        ssize_t n = recvfrom(u->fd, buf, sizeof buf, MSG_DONTWAIT, (struct sockaddr *)&from, &from_len);
        int err;
        if (n < 0) {
            if (errno == EAGAIN || errno == EWOULDBLOCK)
                break;
            if (errno == ECONNREFUSED || errno == EINTR)   /* ICMP port unreachable after a send: not data */
                continue;
            s->socket_errors++;
            rc = -1;
            break;
        }
        s->rx++;
        if (!same_peer(u, &from, from_len)) {
            s->dropped[0]++;
            continue;
        }
        err = birthsim_rt_decode_sensor(u->key, buf, (size_t)n, &m);
        if (err == BIRTHSIM_RT_E_AUTH) {
            s->dropped[1]++;
            continue;
        }
        if (err) {
            s->pkt[err]++;
            if (n_err++ == 0) {
                s->pkt_last[0] = err;
                s->pkt_last[1] = (double)n;
                s->pkt_last[2] = n > 2 ? buf[2] : NAN;
                s->pkt_last[3] = n >= 8 ? (double)((uint32_t)buf[4] | (uint32_t)buf[5] << 8 | (uint32_t)buf[6] << 16 |
                                                   (uint32_t)buf[7] << 24) : NAN;
            }
            continue;
        }
        if (birthsim_rt_seq_check(&u->guard, m.seq, m.echo_seq)) {
            s->dropped[2]++;
            continue;
        }
        birthsim_rt_seq_accept(&u->guard, m.seq, m.echo_seq);
        newest = m;
        have = 1;
    }
    in[BIRTHSIM_TICK_IN_N_PKT_ERR] = n_err;
    in[BIRTHSIM_TICK_IN_NEW_SAMPLE] = have;
    if (have) {
        double age = NAN;
        uint32_t e = newest.echo_seq;
        if (e && u->hist_seq[e % HISTORY] == e)
            age = now - u->hist_t[e % HISTORY];
        u->last_seq = newest.seq;
        in[BIRTHSIM_TICK_IN_T_RX] = now;
        in[BIRTHSIM_TICK_IN_SEQ] = newest.seq;
        in[BIRTHSIM_TICK_IN_T_RIG] = newest.t_send;
        for (i = 0; i < 4; i++)
            in[BIRTHSIM_TICK_IN_G_VOLTS + i] = newest.volts[i];
        in[BIRTHSIM_TICK_IN_G_POSE] = newest.pose[0];
        in[BIRTHSIM_TICK_IN_G_POSE + 1] = newest.pose[1];
        in[BIRTHSIM_TICK_IN_TRACKER_AGE] = newest.tracker_age;
        in[BIRTHSIM_TICK_IN_TRACKER_SEQ] = newest.tracker_seq;
        in[BIRTHSIM_TICK_IN_AGE_BOUND] = age;
        in[BIRTHSIM_TICK_IN_RIG_FLAGS] = newest.flags;
    }
    return rc;
}

static int udp_write(void *ctx, double now, const double *U, int safe, uint32_t state)
{
    birthsim_rt_udp *u = ctx;
    birthsim_rt_command c;
    uint8_t buf[BIRTHSIM_RT_COMMAND_SIZE];
    size_t n;
    int i;
    u->tx_seq = birthsim_rt_next_seq(u->tx_seq);
    c.seq = u->tx_seq;
    c.t_send = now;
    c.flags = safe ? BIRTHSIM_RT_CMD_SAFE : 0;
    for (i = 0; i < 4; i++)
        c.U[i] = U[i];
    c.echo_seq = u->last_seq;
    c.loop_state = state;
    n = birthsim_rt_encode_command(u->key, &c, buf);
    u->hist_seq[c.seq % HISTORY] = c.seq;
    u->hist_t[c.seq % HISTORY] = now;
    if (send(u->fd, buf, n, MSG_DONTWAIT | MSG_NOSIGNAL) != (ssize_t)n)
        return -1;                      /* the target is not there (yet): its silence is the watchdog's */
    u->stats.tx++;
    return 0;
}

static void udp_close(void *ctx)
{
    (void)ctx;                          /* the socket is the supervisor's session: it closes it */
}

int birthsim_rt_udp_open(birthsim_rt_udp *u, int fd, const uint8_t key[BIRTHSIM_RT_KEY], birthsim_rt_io *io)
{
    memset(u, 0, sizeof *u);
    u->fd = fd;
    memcpy(u->key, key, BIRTHSIM_RT_KEY);
    u->peer_len = sizeof u->peer;
    if (getpeername(fd, (struct sockaddr *)&u->peer, &u->peer_len) != 0)
        return -1;
    io->name = "udp";
    io->ctx = u;
    io->read = udp_read;
    io->write = udp_write;
    io->close = udp_close;
    io->stats = &u->stats;
    return 0;
}

int birthsim_rt_udp_driver_open(const birthsim_rt_driver_args *a, birthsim_rt_io *io, char *err, size_t n_err)
{
    static birthsim_rt_udp u;                  /* one session per process */
    if (a->udp_fd < 0) {
        snprintf(err, n_err, "--driver udp needs --udp-fd (the session's socket, from python -m birthsim.loop)");
        return -1;
    }
    if (birthsim_rt_udp_open(&u, a->udp_fd, a->key, io) != 0) {
        snprintf(err, n_err, "--udp-fd is not a connected socket (the session's peer comes from the supervisor)");
        return -1;
    }
    return 0;
}
