"""Named vector layouts and the controller table: one declaration, every consumer agrees.

- the manifest records every layout with names and units, and the C header's offsets are
  the layout's (parsed back from generated/birthsim_sizes.h);
- the C driver's log row is the layout ``log`` (the simulator's columns);
- an unknown controller is refused by name everywhere;
- a third controller is one table entry: generated, compiled, simulated (here a copy of
  the impedance law under another name, which must reproduce the impedance run bit for bit).
"""
from __future__ import annotations

import re

import numpy as np
import pytest

from birthsim import loader, scenario, sim
from birthsim_models import controller_table
from birthsim_models import layout as L

from conftest import GENERATED


def _header_macros() -> dict[str, int]:
    text = (GENERATED / "birthsim_sizes.h").read_text()
    pattern = r"#define (BIRTHSIM_\w+) (-?\d+)\s*(?:/\*.*\*/)?\s*$"      # an element's unit and doc may follow
    return {m.group(1): int(m.group(2)) for m in re.finditer(pattern, text, re.M)}


@pytest.mark.parametrize("lay", L.ALL, ids=lambda lay: lay.name)
def test_manifest_records_every_layout(lib, lay):
    rec = lib.manifest["layouts"][lay.name]
    assert [e["name"] for e in rec["elements"]] == list(lay.names)
    assert [e["unit"] for e in rec["elements"]] == list(lay.units)
    assert all(e["unit"] for e in rec["elements"]), "every element has a unit"


@pytest.mark.parametrize("lay", L.ALL, ids=lambda lay: lay.name)
def test_header_offsets_are_the_layout(lay):
    macros = _header_macros()
    tag = lay.name.upper()
    assert macros[f"BIRTHSIM_{tag}_N"] == lay.size
    for i, n in enumerate(lay.names):
        assert macros[f"BIRTHSIM_{tag}_{re.sub(r'[^A-Za-z0-9]', '_', n).upper()}"] == i
    for g, s in lay.groups.items():
        cg = re.sub(r"[^A-Za-z0-9]", "_", g).upper()
        assert (macros[f"BIRTHSIM_{tag}_G_{cg}"], macros[f"BIRTHSIM_{tag}_G_{cg}_N"]) == (s.start, s.stop - s.start)


def test_function_shapes_follow_the_layouts(lib):
    fn = {f["name"]: f for f in lib.manifest["functions"]}
    for c in controller_table.NAMES:
        ins = {i["name"]: i["shape"][0] for i in fn[c]["inputs"]}
        outs = {o["name"]: o["shape"][0] for o in fn[c]["outputs"]}
        assert (ins["meas"], ins["ref"], ins["sched"], ins["xi"]) == (L.MEAS.size, L.REF.size, L.SCHED.size, L.XI.size)
        assert {b: outs[b] for b in outs if b in L.LOG.groups} == \
            {b: s.stop - s.start for b, s in L.LOG.groups.items() if b in outs}
    assert fn["plant_step"]["inputs"][0]["shape"][0] == L.STATE.size
    assert lib.manifest["log_columns"] == list(L.LOG.names)


def test_layout_lookup_and_packing():
    assert L.STATE["P"] == slice(4, 8) and L.STATE["y2"] == 1 and L.STATE["y1", "v1"] == [0, 2]
    with pytest.raises(KeyError, match="no element 'y3'"):
        L.STATE.index("y3")
    ref = L.ref_from_jets(np.array([1.0, 2.0]), np.array([3.0, 4.0]), np.zeros(2), np.zeros(2),
                          np.array([5.0, 6.0]), np.array([7.0, 8.0]))
    assert ref.shape == (L.REF.size,)
    assert (ref[L.REF["y_d1"]], ref[L.REF["y_d2"]], ref[L.REF["v_d2"]]) == (1.0, 2.0, 4.0)
    assert (ref[L.REF["K_pneud2"]], ref[L.REF["dK_pneud1"]]) == (6.0, 7.0)
    with pytest.raises(KeyError, match="missing"):
        L.SCHED.pack({"K_clx": 1.0})


def test_the_c_driver_reads_meas_from_the_state_by_name():
    """BIRTHSIM_MEAS_FROM_STATE of the header: for each element of meas, the state element of that name."""
    text = (GENERATED / "birthsim_sizes.h").read_text()
    m = re.search(r"#define BIRTHSIM_MEAS_FROM_STATE \{([0-9, ]+)\}", text)
    assert m, "BIRTHSIM_MEAS_FROM_STATE missing from birthsim_sizes.h"
    src = [int(v) for v in m.group(1).split(",")]
    assert [L.STATE.names[i] for i in src] == list(L.MEAS.names)


def test_unknown_controller_is_refused_by_name(lib):
    sc = scenario.load("disturbance", ["duration=0.01", "settle=0"])
    with pytest.raises(controller_table.UnknownControllerError, match="unknown controller 'pid'.*backstepping"):
        sim.simulate(lib, sc, "pid", progress=False)
    with pytest.raises(loader.DriverError, match="unknown controller 'pid'"):
        lib.driver.controller_id("pid")


def test_driver_checks_its_buffers(lib):
    drv = lib.driver
    p = np.ascontiguousarray(scenario.load("disturbance").p_plant())
    x, U, F = np.zeros(L.STATE.size), np.full(L.VOLTAGES.size, 5.0), np.zeros(L.FORCE.size)
    with pytest.raises(loader.DriverError, match="x: shape"):
        drv.plant_advance(1, 1e-4, p, np.zeros(L.STATE.size - 1), U, F)
    with pytest.raises(loader.DriverError, match="U: expected a float64"):
        drv.plant_advance(1, 1e-4, p, x, U.astype(np.float32), F)
    with pytest.raises(loader.DriverError, match="C-contiguous"):
        drv.plant_advance(1, 1e-4, p, x, np.full(2 * L.VOLTAGES.size, 5.0)[::2], F)
    ro = x.copy()
    ro.flags.writeable = False
    with pytest.raises(loader.DriverError, match="writeable"):
        drv.plant_advance(1, 1e-4, p, ro, U, F)


def test_a_third_controller_is_one_table_entry(lib, tmp_path, monkeypatch):
    """Generate, compile, load and simulate with one more entry in the controller table."""
    from birthsim_codegen import build, emit

    extra = controller_table.Controller("impedance_copy", "impedance", "impedance (copy)", "cpy", "tab:green",
                                        ":", "test: the impedance law under another name")
    monkeypatch.setattr(controller_table, "CONTROLLERS", controller_table.CONTROLLERS + (extra,))
    monkeypatch.setattr(controller_table, "NAMES", controller_table.NAMES + (extra.name,))
    out = tmp_path / "generated"
    manifest = emit.generate(out)
    assert [c["name"] for c in manifest["controllers"]][-1] == "impedance_copy"
    so = build.compile_library(out, manifest, out=tmp_path / "libthird.so")
    third = loader.load(manifest_path=out / "manifest.json", library=so)
    sc = scenario.load("disturbance", ["duration=1.5", "settle=0.5"])
    a = sim.simulate(third, sc, "impedance_copy", progress=False)
    b = sim.simulate(lib, sc, "impedance", progress=False)
    assert a.log.tobytes() == b.log.tobytes()
