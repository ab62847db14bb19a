"""The native tests of the core's pure functions (tests/c/test_core.c), built
with ASan and UBSan by tests/c/run.sh, as one pytest item per build: with
SIMD (SSE, what x86-64 runs) and portable (-DBVH_NO_SIMD: the plain C the
core compiles to where there is no SSE, as on ARM)."""

import os
import re
import shutil
import subprocess

import pytest

HERE = os.path.dirname(os.path.abspath(__file__))
RUN = os.path.join(HERE, "c", "run.sh")


@pytest.mark.parametrize("extra", ["", "-DBVH_NO_SIMD"], ids=["simd", "portable"])
def test_native_core(extra):
    cc = os.environ.get("CC", "cc")
    if shutil.which(cc) is None:
        pytest.skip(f"no C compiler ({cc!r} not on PATH): native core tests not run")
    # The runner's binary links its own sanitizer runtimes; a preload from
    # tools/dev/sanitize.sh would load them into the compiler as well.
    env = {k: v for k, v in os.environ.items() if k not in ("LD_PRELOAD", "ASAN_OPTIONS", "UBSAN_OPTIONS")}
    if extra:
        env["EXTRA_CFLAGS"] = (env.get("EXTRA_CFLAGS", "") + " " + extra).strip()
        env["CTEST_BUILD_DIR"] = os.path.join(os.path.dirname(HERE), "build", "ctest-portable")
    res = subprocess.run(["bash", RUN], capture_output=True, text=True, timeout=300, env=env)
    summary = re.findall(r"^(\d+) passed, (\d+) failed$", res.stdout, re.M)
    assert res.returncode == 0 and summary and summary[-1][1] == "0", (
        f"tests/c/run.sh exited {res.returncode}\n--- stdout\n{res.stdout[-4000:]}\n--- stderr\n{res.stderr[-8000:]}")
