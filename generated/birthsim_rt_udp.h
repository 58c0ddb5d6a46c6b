/*
 * birthsim real-time loop: the UDP v2 driver (birthsim_rt_io.h) for the rig of
 * `python -m birthsim.rig` or an I/O board speaking protocol v2 (hand-written; copied into
 * generated/ by codegen; compiled into birthsim-rt only).  The Python twin: rt/rig_io.py UdpRig.
 */
#ifndef BIRTHSIM_RT_UDP_H
#define BIRTHSIM_RT_UDP_H

#include <sys/socket.h>

#include "birthsim_rt_io.h"

#define BIRTHSIM_RT_UDP_HISTORY 4096     /* commands whose send times are kept for the echo age bound (UdpRig.HISTORY) */
#define BIRTHSIM_RT_UDP_RX_PER_TICK 64   /* datagrams read per tick at most; the rest wait for the next tick */

typedef struct {
    int fd;                                    /* the session's connected UDP socket (not owned) */
    uint8_t key[BIRTHSIM_RT_KEY];
    struct sockaddr_storage peer;
    socklen_t peer_len;
    birthsim_rt_seqguard guard;
    uint32_t last_seq;                         /* the newest sample accepted (0: none), echoed */
    uint32_t tx_seq;
    uint32_t hist_seq[BIRTHSIM_RT_UDP_HISTORY];
    double hist_t[BIRTHSIM_RT_UDP_HISTORY];
    birthsim_rt_io_stats stats;
} birthsim_rt_udp;

/* Open the driver on a connected UDP socket with the session's key; fills io.  Returns 0, or -1
 * if fd is not a connected socket (the session's peer comes from the supervisor). */
int birthsim_rt_udp_open(birthsim_rt_udp *u, int fd, const uint8_t key[BIRTHSIM_RT_KEY], birthsim_rt_io *io);
/* The driver's open of birthsim_rt_drivers.c (--driver udp): birthsim_rt_udp_open on a->udp_fd, a->key. */
int birthsim_rt_udp_driver_open(const birthsim_rt_driver_args *a, birthsim_rt_io *io, char *err, size_t n_err);

#endif
