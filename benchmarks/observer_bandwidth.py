"""The external-force observer's bandwidth against its noise: ``python benchmarks/observer_bandwidth.py``.

For K_O = ``ctl_obs_bw`` in :data:`BANDWIDTHS` (1/s), the full-model controller on the
disturbance scenario (section 7.2), with the exact state and under rig sensing (seed 1):

- F_hat against the push through the ideal first-order low-pass dF/dt = K_O (F - F_hat)
  (RMS and largest difference after the settle time, N);
- the largest deviation from the ideal impedance over the 33 mm pushes after the settle time
  (``birthsim.transients.impedance``, mm);
- the worst settled single-axis Table 4 entry (eq. B.1, %).

One line per setting; docs/findings.md quotes the output.
"""
from __future__ import annotations

import numpy as np

import birthsim
from birthsim import metrics, scenario, sim, transients
from birthsim.logio import observed_force

BANDWIDTHS = (50.0, 100.0, 200.0, 500.0, 1000.0)      # 1/s: from 4 times below the default to the bound


def low_passed(F: np.ndarray, K_O: float, dt: float) -> np.ndarray:
    """F through dF_hat/dt = K_O (F - F_hat), exact per period with F held, from 0."""
    a, out = np.exp(-K_O * dt), np.zeros_like(F)
    for k in range(1, F.shape[0]):
        out[k] = a * out[k - 1] + (1 - a) * F[k - 1]
    return out


def measure(lib, sensing: str, K_O: float) -> str:
    over = [f"ctl_params.ctl_obs_bw={K_O}"] + (["sensors.mode=rig"] if sensing == "rig" else [])
    sc = scenario.load("disturbance", over)
    r = sim.simulate(lib, sc, "backstepping_full", progress=False)
    keep = r.t >= sc.settle
    err = (observed_force(lib, r) - low_passed(r.inputs.fext[: r.n], K_O, sc.dt_control))[keep]
    pushes = [e for e in transients.impedance(lib, r, transients.plateaus(lib, r))
              if not e["startup"] and abs(e["step_mm"]) > 30.0]
    worst = max(abs(e[f"err_{ax}_pct"]) for e in metrics.stiffness(r) for ax in "xy"
                if e[f"err_{ax}_pct"] is not None and e["settled"] and e["direction"] != "xy")
    return (f"{sensing:5s} K_O {K_O:6.0f} 1/s   F_hat - low-passed F: rms {np.sqrt(np.mean(err ** 2)):6.3f} N, "
            f"max {np.abs(err).max():7.2f} N   deviation from the ideal impedance "
            f"{max(e['imp_dev_mm'] for e in pushes):6.3f} mm   worst single-axis |E| {worst:5.2f} %   {r.status}")


def main() -> None:
    lib = birthsim.load()
    for sensing in ("exact", "rig"):
        for K_O in BANDWIDTHS:
            print(measure(lib, sensing, K_O), flush=True)


if __name__ == "__main__":
    main()
