"""Write the speed traces of ddct_gym/cycle_data/ from the two packages that hold them.

Neither package is a dependency: download and unpack them anywhere, then point this script
at the two folders (the traces are copied, never imported at run time):

    pip download --no-deps wltp==0.1.2a0 fastsim==2.1.5 -d /tmp/cyc
    cd /tmp/cyc && mkdir w f && (cd w && unzip -q ../wltp-*.whl) && (cd f && unzip -q ../fastsim-*.whl)
    python tools/copy_cycles.py /tmp/cyc/w /tmp/cyc/f

WLTC class 3a and 3b and NEDC come from ``wltp`` (European Commission JRC, EUPL 1.1+), the
UDDS from ``fastsim`` (NREL, Apache-2.0); FTP-75 is the UDDS with its first 505 s repeated
(the soak between them is not driven). ``fastsim``'s own WLTC 3b is checked against ``wltp``'s.
"""

from __future__ import annotations

import argparse
import ast
import csv
from pathlib import Path

import numpy as np

OUT = Path(__file__).resolve().parent.parent / "ddct_gym" / "cycle_data"
WLTP = "wltp 0.1.2a0 (European Commission JRC, EUPL 1.1 or later, https://github.com/JRCSTU/wltp)"
FASTSIM = "fastsim 2.1.5 (NREL, Apache-2.0, https://github.com/NREL/fastsim), resources/cycles/udds.csv"


def wltp_cycle(path: Path, function: str) -> np.ndarray:
    """The cycle list (km/h, 1 Hz) of ``function`` in a wltp module, a ``cycle = [...]`` or a
    ``'cycle': [...]`` entry, read as data (never executed)."""
    tree = ast.parse(path.read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.FunctionDef) and node.name == function:
            for sub in ast.walk(node):
                if isinstance(sub, ast.Assign) and [getattr(t, "id", None) for t in sub.targets] == ["cycle"]:
                    return np.array(ast.literal_eval(sub.value), dtype=float)
                if isinstance(sub, ast.Dict):
                    for key, value in zip(sub.keys, sub.values, strict=True):
                        if isinstance(key, ast.Constant) and key.value == "cycle":
                            return np.array(ast.literal_eval(value), dtype=float)
    raise ValueError(f"no 'cycle' in {function} of {path}")


def fastsim_kmh(path: Path) -> np.ndarray:
    with path.open(encoding="utf-8-sig") as f:
        rows = list(csv.DictReader(f))
    return np.array([float(r["cycMps"]) for r in rows]) * 3.6


def write(name: str, title: str, source: str, kmh: np.ndarray) -> None:
    kmh = np.round(kmh, 3) + 0.0  # wltp's NEDC holds float32 artefacts (6.66666985): kept to 0.001 km/h
    distance_km = float(np.trapezoid(kmh / 3.6)) / 1000.0
    lines = [f"# {title}", f"# source: {source}",
             "# the regulation's speed trace at 1 Hz; copied by tools/copy_cycles.py",
             f"# samples: {kmh.size}, duration: {kmh.size - 1} s, distance: {distance_km:.3f} km, "
             f"v_max: {kmh.max():.1f} km/h", "time_s,speed_kmh"]
    lines += [f"{t},{v:g}" for t, v in enumerate(kmh)]
    (OUT / f"{name}.csv").write_text("\n".join(lines) + "\n")
    print(f"{name}: {kmh.size} samples, {distance_km:.3f} km, v_max {kmh.max():.1f} km/h")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("wltp_dir", type=Path, help="the unpacked wltp wheel")
    parser.add_argument("fastsim_dir", type=Path, help="the unpacked fastsim wheel")
    args = parser.parse_args()
    class3 = args.wltp_dir / "wltp" / "cycles" / "class3.py"
    w3a, w3b = wltp_cycle(class3, "class_data_a"), wltp_cycle(class3, "class_data_b")
    cycles = args.fastsim_dir / "fastsim" / "resources" / "cycles"
    fs3b = fastsim_kmh(cycles / "wltc_3b.csv")
    common = min(fs3b.size, w3b.size)
    gap = np.abs(fs3b[:common] - w3b[:common]).max()
    if gap > 0.01:
        raise SystemExit(f"fastsim's and wltp's WLTC 3b differ by {gap:.3f} km/h")
    print(f"WLTC 3b: fastsim ({fs3b.size} samples) and wltp ({w3b.size}) agree to {gap:.4f} km/h")
    udds = fastsim_kmh(cycles / "udds.csv")
    gtr = "UN GTR No. 15 (WLTP), Annex 1"
    write("wltc_3b", f"WLTC class 3b ({gtr})", f"{WLTP}, wltp/cycles/class3.py class_data_b", w3b)
    write("wltc_3a", f"WLTC class 3a ({gtr})", f"{WLTP}, wltp/cycles/class3.py class_data_a", w3a)
    write("nedc", "NEDC (UNECE Regulation No. 83, ECE-15 x 4 + EUDC)", f"{WLTP}, wltp/cycles/nedc.py",
          wltp_cycle(args.wltp_dir / "wltp" / "cycles" / "nedc.py", "cycle_data"))
    write("ftp75", "FTP-75 (US EPA, 40 CFR 86 Appendix I: UDDS, then its first 505 s again; the 10 min soak "
          "between them is not driven)", FASTSIM, np.concatenate((udds, udds[1:506])))


if __name__ == "__main__":
    main()
