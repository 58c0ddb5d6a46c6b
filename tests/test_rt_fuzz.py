"""A bounded fuzz of the link's C decoder (``birthsim_rt_proto.c``) under AddressSanitizer and
UndefinedBehaviorSanitizer: :data:`N` random and mutated datagrams (bit flips, truncation, bytes
appended, length fields, header bytes, payloads re-signed, replayed sequence numbers), a fixed seed
(the same datagrams on every run).  The harness, ``tests/data/fuzz_rt_proto.c``, says what it sends
and checks.

The compiler must support ``-fsanitize=address,undefined``: without it the test is skipped locally
and fails when ``CI`` is set (a CI image without the sanitizers would otherwise pass silently).
"""
import json
import os
import shutil
import subprocess
from pathlib import Path

import pytest

from birthsim_codegen import provenance

HARNESS = Path(__file__).parent / "data" / "fuzz_rt_proto.c"
GENERATED = provenance.GENERATED
N = 100_000             # datagrams (each decoded four ways) and replay-rule steps; about 1 s of CPU here
SEED = 22               # the run's seed: the datagrams are a function of it
SANITIZE = ["-fsanitize=address,undefined", "-fno-sanitize-recover=all", "-fno-omit-frame-pointer"]
FLAGS = ["-std=c99", "-O1", "-g", "-Wall", "-Wextra", "-Werror", "-pedantic"]
# every check of the decoder is reached (protocol.decode's order), and valid datagrams are accepted
KINDS = ("ok", "short", "magic", "version", "type", "length", "truncated", "oversize", "crc", "auth")


def _no_sanitizers(why):
    msg = f"the C compiler cannot build and run with {' '.join(SANITIZE[:2])}: {why}"
    if os.environ.get("CI"):
        pytest.fail(msg)
    pytest.skip(msg)


@pytest.fixture(scope="module")
def fuzzer(tmp_path_factory):
    cc = shutil.which(os.environ.get("CC", "gcc"))
    if cc is None:
        _no_sanitizers("no C compiler")
    tmp = tmp_path_factory.mktemp("fuzz")
    probe = tmp / "probe.c"
    probe.write_text("#include <stdlib.h>\nint main(void) { char *p = malloc(4); p[0] = 0; free(p); return 0; }\n")
    try:
        subprocess.run([cc, *SANITIZE, "-o", str(tmp / "probe"), str(probe)], check=True, capture_output=True,
                       timeout=120)
        subprocess.run([str(tmp / "probe")], check=True, capture_output=True, timeout=60)
    except (subprocess.CalledProcessError, OSError) as exc:
        _no_sanitizers(getattr(exc, "stderr", b"").decode(errors="replace").strip()[-300:] or str(exc))
    exe = tmp / "fuzz_rt_proto"
    subprocess.run([cc, *FLAGS, *SANITIZE, "-I", str(GENERATED), "-o", str(exe), str(HARNESS),
                    str(GENERATED / "birthsim_rt_proto.c")], check=True, timeout=300)
    return exe


def test_decoder_under_asan_and_ubsan_on_random_and_mutated_datagrams(fuzzer):
    env = {**os.environ, "ASAN_OPTIONS": "detect_leaks=1:abort_on_error=0",
           "UBSAN_OPTIONS": "print_stacktrace=1:halt_on_error=1"}
    res = subprocess.run([str(fuzzer), str(N), str(SEED)], capture_output=True, text=True, timeout=600, env=env)
    assert res.returncode == 0, res.stderr[-4000:]
    assert "runtime error" not in res.stderr and "AddressSanitizer" not in res.stderr, res.stderr[-4000:]
    counts = json.loads(res.stdout)
    assert counts["n"] == N
    for typ in ("sensor", "command"):
        assert sum(counts[typ].values()) == N
        missing = [k for k in KINDS if counts[typ].get(k, 0) == 0]
        assert not missing, (typ, missing, counts)


def test_the_fuzz_is_deterministic(fuzzer):
    a, b = (subprocess.run([str(fuzzer), "2000", str(SEED)], capture_output=True, text=True, timeout=120,
                           check=True).stdout for _ in range(2))
    c = subprocess.run([str(fuzzer), "2000", str(SEED + 1)], capture_output=True, text=True, timeout=120,
                       check=True).stdout
    assert a == b and a != c
