"""State estimation for the controller: what ``meas`` = (y1, y2, v1, v2, P_p1, P_n1, P_p2, P_n2) needs.

The derivations only: the estimators run in C, ``birthsim_estimate`` of
``generated/birthsim_sense.c``, called by the control tick (``birthsim_tick.c``) once per tick.

The rig measures four chamber pressures at the control rate and the end-effector pose at
the tracker's rate (80-250 Hz, with noise and latency, NOTES 3).  The estimators run in C
(``birthsim_estimate`` of ``generated/birthsim_sense.c``, one call per tick), the same code
as the simulator's rig sensing; this module derives them.  Settings:
:class:`birthsim.sensing.EstimatorSettings` (``--set estimator.kind=...``).

Both take the **piston positions** y = IKM(pose) (eqs. 4, 10; generated ``ikm``) of each new
tracker sample and give **positions and velocities at the control rate**:

**alpha-beta** (``kind = "alpha_beta"``): an alpha-beta tracker per joint
  (a steady-state Kalman-type filter for a constant-velocity model), with gains from a
  *bandwidth*: both poles of the discrete error dynamics at z = r = exp(-w dt), w = 2 pi
  ``bandwidth_hz``, dt the interval between tracker samples::

      predict to the sample's time:  y- = y + v (t_m - t);   e = y_meas - y-
      correct:                       y = y- + alpha e,  v = v + (beta / dt) e
      alpha = 1 - r^2,  beta = (1 - r)^2      (characteristic z^2 - (2 - alpha - beta) z + (1 - alpha) = (z - r)^2)

  The sample's measurement time t_m = arrival time - its age (the tracker latency is
  carried by the protocol), so the latency is compensated by extrapolating at the
  estimated velocity to the current tick.  Equivalent continuous observer: a double pole
  at s = -w; the velocity estimate is the derivative seen through a critically damped
  second-order low-pass of corner w.  Default 12 Hz (``estimator.bandwidth_hz``): above
  the closed-loop motion of the robot (a few Hz, section 7).  Its velocity carries the
  tracker's noise, differentiated: 65 mm/s RMS at rest with the default tracker, where
  the controllers' friction compensation needs a few mm/s (docs/findings.md).

**Kalman** (``kind = "kalman"``, the default): an extended Kalman filter on (y1, y2, v1, v2, d1, d2),
whose prediction is the plant model: the acceleration the measured pressures explain
(eq. 5 with the controller's friction, ``est_accel`` generated from
:mod:`birthsim_models.estimation`, with its Jacobians) plus ``d``, what nothing measured
explains (the external force above all), a random walk.  Per tick:

::

  predict over dt:  dv = (I - dt A_v)^-1 dt (a(q, v, P) + d)   (linearly implicit: friction is stiff)
                    v += dv,  q += dt (v + dv / 2),  Sigma = F Sigma F^T + diag(0, 0, q_acc^2 dt, q_dist^2 dt)
  a sample taken at t_m:  update the estimate kept for t_m (H = [I 0 0],
                    R = sigma_pos^2 (J^T J)^-1, the tracker's noise seen through the IKM),
                    then replay the predictions since with the pressures they used

so the tracker's latency costs nothing but the replay (the history holds 128 ticks).
The velocity then comes from the pressures, accurate at the control rate, rather than
from the differentiated pose; see docs/findings.md for the tuning and the numbers.

Besides ``meas``, the tick gives the **pneumatic force and stiffness** F_pneu (generated ``f_pneu``, eq. 8)
  and K_pneu (the controller's ``k_pneu``, eq. 15) from the pressures and the estimated positions,
  for monitoring, the arming move and the log (the controller computes its own from ``meas``).
"""
