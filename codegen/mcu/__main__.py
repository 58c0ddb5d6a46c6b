"""``python -m birthsim_codegen.mcu``: build every microcontroller variant into build/mcu/ and print the
size table; ``--run`` replays the recorded ticks on QEMU and compares them with the host library;
``--study`` measures float32 and the map options (birthsim_codegen.mcu.study)."""
from __future__ import annotations

import argparse
import json
import sys

import numpy as np

from . import (OUT, VARIANTS, build, build_tick, closed_loop_study, compare_tick, record, record_tick, run_qemu,
               run_qemu_tick, size_table, soft_double_callers, study)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m birthsim_codegen.mcu", description=__doc__)
    ap.add_argument("--variant", action="append", choices=sorted(VARIANTS), help="build only these (repeatable)")
    ap.add_argument("--run", action="store_true", help="run each firmware on QEMU and compare with the host")
    ap.add_argument("--study", action="store_true", help="float32 and map options over the tracking and "
                                                         "disturbance runs (build/mcu/study.json)")
    a = ap.parse_args(argv)
    from birthsim import valve_maps
    rec = record()
    vmap = valve_maps.default()
    fws, runs, report = [], {}, {"recording": rec.scenario, "variants": {}}
    for name in a.variant or VARIANTS:
        fw = build(VARIANTS[name], rec, vmap)
        fws.append(fw)
        entry = {"flash": fw.flash, "flash_control": fw.flash_control, "text": fw.text, "data": fw.data,
                 "bss": fw.bss, "map_bytes": fw.map_bytes, "zeros_bytes": fw.zeros_bytes,
                 "soft_double": fw.soft_double, "elf": str(fw.elf)}
        if a.run:
            r = run_qemu(fw)
            runs[name] = r
            d = np.abs(r["outputs"] - rec.expected) if r["outputs"].shape == rec.expected.shape else None
            entry.update({"qemu_status": r["returncode"], "stack_used": r["stack"], "insn_per_call": r["insn_per_call"],
                          "max_abs_diff_U_V": None if d is None else float(d[:, :4].max()),
                          "bit_identical_fraction": None if d is None else float(np.mean(d == 0))})
        report["variants"][name] = entry
    print(size_table(fws, runs))
    if a.run:
        for name, e in report["variants"].items():
            print(f"{name}: qemu exit {e['qemu_status']}, max |dU| vs host float64 {e['max_abs_diff_U_V']:.3g} V, "
                  f"bit-identical {100 * e['bit_identical_fraction']:.1f} % of outputs, stack {e['stack_used']}, "
                  f"instructions per tick (mean, max) {e['insn_per_call'][0]:.0f}, {e['insn_per_call'][1]:.0f}")
    # the control tick: float64 and float32 (the generated functions, map and parameters float, the tick's
    # own bookkeeping double: birthsim_codegen.mcu.TICK_HANDWRITTEN)
    trec, tfws, truns = record_tick(), [], {}
    for name in a.variant or VARIANTS:
        fw = build_tick(VARIANTS[name], trec, vmap)
        tfws.append(fw)
        entry = {"flash": fw.flash, "flash_control": fw.flash_control, "data": fw.data, "bss": fw.bss,
                 "soft_double": fw.soft_double, "elf": str(fw.elf)}
        if a.run:
            r = run_qemu_tick(fw)
            truns[name] = r
            entry.update({"qemu_status": r["returncode"], "state_bytes": r["state"], "stack_used": r["stack"],
                          "insn_per_call": r["insn_per_call"],
                          **compare_tick(r["outputs"], trec.expected)})
        if fw.soft_double:
            entry["soft_double_callers"] = soft_double_callers(fw.elf)
        report["variants"][name + "-tick"] = entry
    print("\ncontrol tick:")
    print(size_table(tfws, truns))
    if a.run:
        for name in truns:
            e = report["variants"][name + "-tick"]
            print(f"{name}-tick: qemu exit {e['qemu_status']}, {e['calls']} calls, discrete outputs equal: "
                  f"{e['discrete_equal']}, NaN pattern equal: {e['nan_equal']}, largest difference relative to "
                  f"the output's range {e['max_rel_to_range']:.3g}, max |dU| {e['max_dU_V']:.3g} V, "
                  f"state {e['state_bytes']} B, stack {e['stack_used']}, instructions per call (mean, max) "
                  f"{e['insn_per_call'][0]:.0f}, {e['insn_per_call'][1]:.0f}, ticks beyond one 12-bit DAC step "
                  f"{e['ticks_over_dac_lsb']}")
    for name in (a.variant or VARIANTS):
        callers = report["variants"].get(name + "-tick", {}).get("soft_double_callers")
        if callers:
            print(f"{name}-tick soft-double callers: " + "; ".join(f"{f}: {','.join(r)}" for f, r in callers.items()))
    if a.study:
        report["study"] = study()
        for row in report["study"]["options"]:
            print(f"{row['option']:20} {row['grid']:8} {row['table_bytes']:7d} B  max |dU| domain "
                  f"{row['domain_dU_V']:.3g} V, tracking {row['tracking_dU_V']:.3g} V, disturbance "
                  f"{row['disturbance_dU_V']:.3g} V")
        report["closed_loop"] = cl = closed_loop_study()
        for row in cl["options"]:
            for run in ("tracking", "disturbance"):
                e = row[run]
                extra = (f", Table 4: max |dK_meas| {e['table4_max_dK_N_per_m']:.3g} N/m, max |d err| "
                         f"{e['table4_max_derr_pct']:.3g} %" if "table4_max_dK_N_per_m" in e else
                         ", rms x/y error mm (host -> firmware): " + ", ".join(
                             f"{e['tracking'][k][0]:.4f} -> {e['tracking'][k][1]:.4f}"
                             for k in ("rms_x_mm", "rms_y_mm")))
                print(f"closed loop {row['precision']} arithmetic, {row['map_precision']} table, {run}: "
                      f"{e['ticks']} ticks, max |dU| {e['max_dU_V']:.3g} V, max |dpos| {e['max_dpos_mm']:.3g} mm"
                      + extra)
    OUT.mkdir(parents=True, exist_ok=True)
    (OUT / "report.json").write_text(json.dumps(report, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
