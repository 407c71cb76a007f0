"""A copy of the installed CasADi whose MUMPS and Ipopt call a current OpenBLAS (issue 13).

CasADi's wheel links MUMPS, Ipopt and its LAPACK plugins to its own OpenBLAS
(``libcasadi-tp-openblas.so.0``: 0.3.24 built for CORE2, single-threaded, no AVX), and
``LD_PRELOAD`` cannot replace it. This script builds an overlay: a copy of the ``casadi``
package in which that library is a shim whose BLAS and LAPACK entry points jump to
``scipy-openblas32`` (OpenBLAS 0.3.3x with run-time CPU detection; its symbols carry a
``scipy_`` prefix). Put the overlay first on ``PYTHONPATH`` to run any benchmark on it:

    python benchmarks/blas_overlay.py --dest /tmp/casadi-overlay
    OPENBLAS_NUM_THREADS=1 PYTHONPATH=/tmp/casadi-overlay \
        python benchmarks/ipopt_options.py --N 1000 --starts coarse --tasks A,B,gen4,gen8 \
        --variants '{"current": {}}' --reps 2 --out ''

It measures a question, not a feature: ocp-slosh never loads the overlay itself. It needs gcc,
binutils' ``nm`` and pip (``scipy-openblas32`` is downloaded into ``--wheels`` when absent).
Session 17's measurement is in ``benchmarks/results/blas_overlay_session17.md``.
"""

from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import casadi

BLAS = "libcasadi-tp-openblas.so"


def _symbols(path: Path, flag: str) -> set[str]:
    """Dynamic symbols of a shared library (``flag``: --defined-only or --undefined-only)."""
    out = subprocess.run(["nm", "-D", flag, str(path)], capture_output=True, text=True, check=True)
    return {line.split()[-1].split("@")[0] for line in out.stdout.splitlines() if line.strip()}


def _needs_blas(path: Path) -> bool:
    out = subprocess.run(["readelf", "-d", str(path)], capture_output=True, text=True, check=False)
    return BLAS in out.stdout


def scipy_openblas(wheels: Path) -> Path:
    """The directory of libscipy_openblas.so, from a scipy-openblas32 wheel in ``wheels``
    (downloaded there by pip when none is)."""
    found = sorted(wheels.glob("scipy_openblas32-*.whl"))
    if not found:
        wheels.mkdir(parents=True, exist_ok=True)
        cmd = [sys.executable, "-m", "pip", "download", "--no-deps", "-d", str(wheels)]
        subprocess.run([*cmd, "scipy-openblas32"], check=True)
        found = sorted(wheels.glob("scipy_openblas32-*.whl"))
    target = wheels / found[-1].stem
    if not target.exists():
        with zipfile.ZipFile(found[-1]) as wheel:
            wheel.extractall(target)
    return next(target.rglob("libscipy_openblas.so")).parent


def build(dest: Path, wheels: Path) -> Path:
    """Copy the installed casadi package into ``dest`` and replace its OpenBLAS by the shim;
    returns the package's new directory."""
    source = Path(casadi.__file__).parent
    package = dest / "casadi"
    if package.exists():
        shutil.rmtree(package)
    shutil.copytree(source, package, symlinks=True)
    lib_dir = scipy_openblas(wheels)
    provided = {
        s.removeprefix("scipy_")
        for s in _symbols(lib_dir / "libscipy_openblas.so", "--defined-only")
    }
    wheel_blas = sorted(package.glob(f"{BLAS}*"))
    exported = _symbols(wheel_blas[0], "--defined-only")
    needed: set[str] = set()
    for lib in package.glob("*.so*"):
        if not lib.name.startswith(BLAS) and not lib.is_symlink() and _needs_blas(lib):
            needed |= _symbols(lib, "--undefined-only") & exported
    missing = sorted(needed - provided)
    if missing:
        raise SystemExit(f"scipy-openblas32 lacks {len(missing)} entry points, e.g. {missing[:5]}")
    shim = dest / "blas_shim.c"
    shim.write_text(
        "".join(
            f'__attribute__((naked)) void {s}(void) {{ __asm__("jmp scipy_{s}@PLT"); }}\n'
            for s in sorted(needed)
        )
    )
    built = dest / f"{BLAS}.0"
    subprocess.run(
        [
            "gcc",
            "-shared",
            "-fPIC",
            "-O2",
            "-o",
            str(built),
            str(shim),
            f"-L{lib_dir}",
            "-lscipy_openblas",
            f"-Wl,-rpath,{lib_dir}",
            f"-Wl,-soname,{BLAS}.0",
        ],
        check=True,
    )
    for lib in wheel_blas:
        lib.unlink()
        shutil.copy(built, lib)
    print(f"{len(needed)} BLAS/LAPACK entry points -> {lib_dir / 'libscipy_openblas.so'}")
    return package


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--dest", type=Path, default=Path("/tmp/casadi-overlay"))
    parser.add_argument("--wheels", type=Path, default=Path("/tmp/casadi-overlay-wheels"))
    args = parser.parse_args()
    package = build(args.dest, args.wheels)
    print(f"overlay: {package}\nuse: OPENBLAS_NUM_THREADS=1 PYTHONPATH={args.dest} python ...")


if __name__ == "__main__":
    main()
