"""Calibration round trip on real depth sets (issue 15's acceptance; a minute or two per set, not a test).

For each set: read it with tracktwin's depth reader (scale, sentinels, intrinsics and distortion from its
meta.json), fit the RealSense model (`twin calibrate`'s fit), render the fitted model on the frames' own
geometry with a seed the fit did not use, and compare the unpaired statistics with the real frames':
sigma(z) per 1 m range bin (within 20 % where both have 20 flat patches), the invalid-pixel ratio (within 3
points) and the median hole size (within 1 px). Results go to bench/results/round_trip.json (atomic), with
the command that reruns them; `--table` prints the markdown tables from it.

Default sets: the bundled TUM RGB-D frames (Kinect v1) and Azure Kinect frame (ToF), and, where the workplace's
shared folder has them, its NYU-family Kinect v1 frames (posed). The posed set runs twice: on the frames' own
geometry, and on the twin's SAPIEN renders at the real poses (`twin scenes from-scan --world-up -y`, then
`twin follow`, into out/round_trip/), which is the full real-to-twin path.

Usage: python bench/round_trip.py [NAME=FOLDER ...] [--max-frames 20]
       python bench/round_trip.py --table
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from importlib import resources
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
RESULTS = ROOT / "bench" / "results" / "round_trip.json"
SHARED = ROOT.parent / "shared"


def default_sets() -> dict[str, Path]:
    sets = {"tum_kinect_v1": Path(str(resources.files("assets.realdepth_sample"))),
            "azure_kinect_tof": Path(str(resources.files("assets.realdepth_tof")))}
    nyu = SHARED / "realdepth-more" / "kinect_v1_nyu"
    if nyu.is_dir():
        sets["nyu_kinect_v1"] = nyu
        sets["nyu_kinect_v1_twin_pairs"] = twin_pairs(nyu, ROOT / "out" / "round_trip" / "nyu", "-y")
    return sets


def twin_pairs(folder: Path, out: Path, world_up: str) -> Path:
    """The twin's pairs for a posed real folder: its scan as a scene, then the twin rendered at its poses."""
    twin = [sys.executable, "-m", "twin.cli"]
    subprocess.run([*twin, "scenes", "from-scan", str(folder), f"--world-up={world_up}", "--out",
                    str(out / "scene")], check=True, cwd=ROOT)
    subprocess.run([*twin, "follow", str(folder), "--scene", str(out / "scene"), "--out", str(out / "pairs"),
                    "--format", "folder"], check=True, cwd=ROOT)
    return out / "pairs"


def run_set(name: str, folder: Path, max_frames: int) -> dict:
    from real.calibrate import fit_realsense, load_input

    t = time.perf_counter()
    real, clean, cameras, note = load_input(folder)
    _, report = fit_realsense(real, cameras, clean, max_frames=max_frames, progress=True)
    k = cameras[0]
    return {"set": name, "folder": str(folder), "reading": note, "frames": report["frames_used"],
            "size": f"{k.width}x{k.height}", "method": report["method"], "seconds": round(time.perf_counter() - t, 1),
            "params": report["params"], "round_trip": report["round_trip"], "warnings": report["warnings"],
            "command": f"python bench/round_trip.py {name}={folder} --max-frames {max_frames}"}


def table(results: dict) -> str:
    """One markdown table per set: sigma per range bin, then the invalid ratio and the median hole size."""
    from real.calibrate import round_trip_rows

    out = []
    for name, r in results["sets"].items():
        trip = r["round_trip"]
        out += [f"**{name}** ({r['frames']} frames at {r['size']}; round trip "
                f"{'passed' if trip['passed'] else 'FAILED'}; fit {r['seconds']} s)", "",
                "| statistic | real | twin (fitted) | patches real / twin | result |", "|---|---|---|---|---|"]
        out += [f"| {row['statistic']} | {row['real']} | {row['twin']} | {row['patches real / twin']} | "
                f"{row['result']} |" for row in round_trip_rows(trip)]
        out.append("")
    return "\n".join(out)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("sets", nargs="*", metavar="NAME=FOLDER", help="sets to run (default: the sets above)")
    p.add_argument("--max-frames", type=int, default=20, help="frames per set the fit uses (default 20)")
    p.add_argument("--table", action="store_true", help="print the tables from the results file and stop")
    a = p.parse_args()
    results = json.loads(RESULTS.read_text()) if RESULTS.exists() else {"sets": {}}
    if a.table:
        print(table(results))
        return 0
    from scenes.atomic import write_json_atomic

    sets = dict(s.split("=", 1) for s in a.sets) if a.sets else default_sets()
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True,
                            cwd=ROOT).stdout.strip()
    for name, folder in sets.items():
        results["sets"][name] = {**run_set(name, Path(folder), a.max_frames), "commit": commit}
        RESULTS.parent.mkdir(parents=True, exist_ok=True)
        write_json_atomic(RESULTS, results)
    print(table({"sets": {n: results["sets"][n] for n in sets}}))
    return 0 if all(results["sets"][n]["round_trip"]["passed"] for n in sets) else 1


if __name__ == "__main__":
    raise SystemExit(main())
