"""Pack the built core into an abi3 wheel for the Blender extension.

Usage:
    python tools/make_wheel.py --so build/extension/_core.abi3.so --version 0.1.0 --out DIR

Writes DIR/kajiya_core-<version>-cp311-abi3-<platform>.whl holding
kajiya_core/__init__.py, kajiya_core/_core.abi3.so and kajiya_core-<v>.dist-info/
(METADATA, WHEEL, RECORD with sha256 hashes), and prints its path. No
setuptools or pip: a wheel is a zip with those three files.

The tag is cp311-abi3 (the core is built with Py_LIMITED_API 3.11, so the one
binary loads in CPython 3.11 and later; Blender's extension tooling accepts a
cp311-abi3 wheel on any Python >= 3.11). The platform is
manylinux_2_28_x86_64 when every GLIBC symbol version the binary needs is at
most 2.28 and it links only libc and libm, otherwise linux_x86_64 (Blender maps
both to its `linux-x64` platform). `--plat` forces one.

The archive is reproducible: fixed timestamps and order, so the same inputs
give the same bytes.
"""

import argparse
import base64
import hashlib
import os
import re
import subprocess
import sys
import zipfile

NAME = "kajiya_core"
PY_TAG, ABI_TAG = "cp311", "abi3"
MANYLINUX = (2, 28)
ALLOWED_LIBS = {"libc.so.6", "libm.so.6"}
EPOCH = (1980, 1, 1, 0, 0, 0)

INIT_PY = '''"""Kajiya's native path-tracing core (the C11 extension `_core`), shipped as a
wheel inside the Kajiya Blender extension. The add-on imports it through
its `native` module."""

__version__ = "{version}"
'''


def glibc_platform(so_path):
    """manylinux_2_28_x86_64 if the binary's needs allow it, else linux_x86_64."""
    try:
        dyn = subprocess.run(["objdump", "-T", so_path], check=True, capture_output=True, text=True).stdout
        needed = subprocess.run(["readelf", "-d", so_path], check=True, capture_output=True, text=True).stdout
    except (OSError, subprocess.CalledProcessError) as e:
        print(f"make_wheel.py: cannot inspect {so_path} ({e}): tagging linux_x86_64", file=sys.stderr)
        return "linux_x86_64"
    versions = {tuple(int(x) for x in v.split(".")) for v in re.findall(r"GLIBC_([0-9][0-9.]*[0-9])", dyn)}
    libs = set(re.findall(r"\(NEEDED\)\s+Shared library: \[([^\]]+)\]", needed))
    newest = max(versions, default=(2, 2, 5))
    if newest[:2] <= MANYLINUX and libs <= ALLOWED_LIBS:
        return "manylinux_%d_%d_x86_64" % MANYLINUX
    print(f"make_wheel.py: {so_path} needs GLIBC {'.'.join(map(str, newest))} and {sorted(libs)}: "
          "tagging linux_x86_64", file=sys.stderr)
    return "linux_x86_64"


def record_line(arcname, data):
    digest = base64.urlsafe_b64encode(hashlib.sha256(data).digest()).rstrip(b"=").decode()
    return f"{arcname},sha256={digest},{len(data)}"


def make_wheel(so_path, version, out_dir, plat=None):
    plat = plat or glibc_platform(so_path)
    tag = f"{PY_TAG}-{ABI_TAG}-{plat}"
    dist_info = f"{NAME}-{version}.dist-info"
    with open(so_path, "rb") as f:
        so = f.read()
    files = [
        (f"{NAME}/__init__.py", INIT_PY.format(version=version).encode(), 0o644),
        (f"{NAME}/_core.abi3.so", so, 0o755),
        (f"{dist_info}/METADATA", (
            "Metadata-Version: 2.1\n"
            f"Name: {NAME}\n"
            f"Version: {version}\n"
            "Summary: Kajiya's native path-tracing core for its Blender extension\n"
            "License: GPL-3.0-or-later\n"
            "Requires-Python: >=3.11\n").encode(), 0o644),
        (f"{dist_info}/WHEEL", (
            "Wheel-Version: 1.0\n"
            "Generator: kajiya tools/make_wheel.py\n"
            "Root-Is-Purelib: false\n"
            f"Tag: {tag}\n").encode(), 0o644),
    ]
    record = "\n".join([record_line(a, d) for a, d, _ in files] + [f"{dist_info}/RECORD,,", ""])
    files.append((f"{dist_info}/RECORD", record.encode(), 0o644))

    os.makedirs(out_dir, exist_ok=True)
    path = os.path.join(out_dir, f"{NAME}-{version}-{tag}.whl")
    tmp = path + ".tmp"
    with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as z:
        for arcname, data, mode in files:
            info = zipfile.ZipInfo(arcname, EPOCH)
            info.external_attr = (0o100000 | mode) << 16
            info.compress_type = zipfile.ZIP_DEFLATED
            z.writestr(info, data)
    os.replace(tmp, path)
    return path


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--so", required=True, help="the built _core.abi3.so")
    p.add_argument("--version", required=True)
    p.add_argument("--out", required=True, help="directory for the .whl")
    p.add_argument("--plat", help="platform tag (default: from the binary's GLIBC needs)")
    args = p.parse_args(argv)
    if not re.fullmatch(r"[0-9]+(\.[0-9]+)*", args.version):
        p.error(f"version {args.version!r} is not N.N.N")
    print(make_wheel(args.so, args.version, args.out, args.plat))
    return 0


if __name__ == "__main__":
    sys.exit(main())
