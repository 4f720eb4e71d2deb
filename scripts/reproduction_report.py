"""Write docs/reproduction.md: the pre-worn study's numbers at several resolutions beside the
paper's (DESIGN §4) and the simulator data of its Table 2.

    python scripts/reproduction_report.py LABEL=STUDY_DIR [LABEL=STUDY_DIR ...]
        [--out docs/reproduction.md]

Each STUDY_DIR is the output of ``hipwear study`` (its ``summary.json`` is read; nothing is
recomputed). A study still running has no ``summary.json``: then its ``fit.json`` and the
runs that have finished (``<run>/result.nc``) are read, and the rest of its column shows "–".
Rates in mm³ per million cycles, depths in µm.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from hipwear.studies import PAPER_VALUES

RATE = 1e9 * 1e6  # m³/cycle → mm³/Mc


def _fmt(v, scale=1.0, digits=3):
    if v is None:
        return "–"
    if isinstance(v, tuple):  # a range
        return "–".join(_fmt(x, scale, digits) for x in v)
    if isinstance(v, list):  # several values
        return " / ".join(_fmt(x, scale, digits) for x in v)
    if isinstance(v, bool):
        return "yes" if v else "no"
    return f"{v * scale:.{digits}g}"


ROWS = [
    # (label, getter(summary) -> value, paper value, scale)
    ("fitted depth d (µm)", lambda s: s["fit"]["depth"], PAPER_VALUES["fit"]["depth"], 1e6),
    ("fitted σ (°)", lambda s: s["fit"]["sigma_deg"], PAPER_VALUES["fit"]["sigma_deg"], 1.0),
    ("fit R²", lambda s: s["fit"]["r_squared"], None, 1.0),
    ("spherical: running-in rate (mm³/Mc)", lambda s: s["runs"]["spherical"]["running_in_rate"],
     PAPER_VALUES["spherical"]["running_in_rate"], RATE),
    ("spherical: steady rate (mm³/Mc)", lambda s: s["runs"]["spherical"]["steady_rate"],
     PAPER_VALUES["spherical"]["steady_rate"], RATE),
    ("spherical: transition (Mc)", lambda s: s["runs"]["spherical"]["transition_cycles"],
     PAPER_VALUES["spherical"]["transition_cycles"], 1e-6),
    ("spherical: total volume at 2 Mc (mm³)", lambda s: s["runs"]["spherical"]["total_volume"],
     None, 1e9),
    ("spherical: max depth cup (µm)", lambda s: s["runs"]["spherical"]["cup_max_depth"],
     PAPER_VALUES["spherical"]["cup_max_depth"], 1e6),
    ("spherical: max depth head (µm)", lambda s: s["runs"]["spherical"]["head_max_depth"],
     PAPER_VALUES["spherical"]["head_max_depth"], 1e6),
    ("spherical: cup / head volume", lambda s: s["runs"]["spherical"]["cup_to_head_volume"],
     PAPER_VALUES["spherical"]["cup_to_head_volume"], 1.0),
    ("spherical: contact centre φ (°)", lambda s: s["runs"]["spherical"]["contact_phi_deg"],
     PAPER_VALUES["spherical"]["contact_phi_deg"], 1.0),
    ("spherical: h_min at the two load peaks, last cycle (nm)",
     lambda s: s["runs"]["spherical"].get("h_min_peaks_last_cycle"),
     PAPER_VALUES["spherical"]["h_min_peaks"], 1e9),
    ("pre-worn: running-in rate (mm³/Mc)", lambda s: s["runs"]["preworn"]["running_in_rate"],
     PAPER_VALUES["preworn"]["running_in_rate"], RATE),
    ("pre-worn: steady rate (mm³/Mc)", lambda s: s["runs"]["preworn"]["steady_rate"],
     PAPER_VALUES["preworn"]["steady_rate"], RATE),
    ("pre-worn: transition (Mc)", lambda s: s["runs"]["preworn"]["transition_cycles"],
     PAPER_VALUES["preworn"]["transition_cycles"], 1e-6),
    ("pre-worn: max depth cup (µm)", lambda s: s["runs"]["preworn"]["cup_max_depth"],
     PAPER_VALUES["preworn"]["cup_max_depth"], 1e6),
    ("pre-worn: max depth head (µm)", lambda s: s["runs"]["preworn"]["head_max_depth"],
     PAPER_VALUES["preworn"]["head_max_depth"], 1e6),
    ("reduction of total wear", lambda s: s["reductions"]["total"],
     PAPER_VALUES["reductions"]["total"], 1.0),
    ("reduction of steady wear rate", lambda s: s["reductions"]["steady"],
     PAPER_VALUES["reductions"]["steady"], 1.0),
    ("reduction of running-in wear rate", lambda s: s["reductions"]["running_in"],
     tuple(1 - PAPER_VALUES["preworn"]["running_in_rate"] / r
           for r in PAPER_VALUES["spherical"]["running_in_rate"]), 1.0),
    ("spherical: running-in rate / steady rate",
     lambda s: s["runs"]["spherical"]["running_in_rate"] / s["runs"]["spherical"]["steady_rate"],
     tuple(r / PAPER_VALUES["spherical"]["steady_rate"]
           for r in PAPER_VALUES["spherical"]["running_in_rate"]), 1.0),
    ("pre-worn: running-in rate / steady rate",
     lambda s: s["runs"]["preworn"]["running_in_rate"] / s["runs"]["preworn"]["steady_rate"],
     PAPER_VALUES["preworn"]["running_in_rate"] / PAPER_VALUES["preworn"]["steady_rate"], 1.0),
    ("pre-worn: running-in ≤ 1.25 × steady (no running-in stage)",
     lambda s: s.get("preworn_loses_running_in"), False, 1.0),
    ("dry Archard: steady rate (mm³/Mc)",
     lambda s: s["runs"].get("dry", {}).get("steady_rate"), None, RATE),
]


RUN_DIRS = ("spherical", "preworn", "dry")
# a summary.json written before session 45 keyed its runs by their labels
OLD_KEYS = {"pre-worn": "preworn", "dry Archard": "dry"}


def load_study(path: Path) -> dict:
    """The study's ``summary.json`` (its runs keyed by their directories, as since session
    45), or what a study in progress has so far."""
    if (path / "summary.json").exists():
        s = json.loads((path / "summary.json").read_text())
        s["runs"] = {OLD_KEYS.get(k, k): v for k, v in s["runs"].items()}
        return s
    from hipwear.config import load_scenario
    from hipwear.results import read_dataset
    from hipwear.studies import run_metrics

    partial: dict = {"runs": {}}
    if (path / "fit.json").exists():
        partial["fit"] = json.loads((path / "fit.json").read_text())
    for sub in RUN_DIRS:
        done = path / sub / "result.nc"
        if done.exists():
            sc = load_scenario(path / sub / "scenario.toml")
            partial["runs"][sub] = run_metrics(read_dataset(done),
                                                 sc.bearing.inclination_deg)
    if not partial["runs"]:
        raise SystemExit(f"{path}: no summary.json and no finished run")
    return partial


def table(studies: dict[str, dict]) -> str:
    head = "| quantity | paper | " + " | ".join(studies) + " |"
    out = [head, "|" + "---|" * (len(studies) + 2)]
    for label, get, paper, scale in ROWS:
        vals = []
        for s in studies.values():
            try:
                vals.append(_fmt(get(s), scale))
            except (KeyError, TypeError):
                vals.append("–")
        out.append(f"| {label} | {_fmt(paper, scale)} | " + " | ".join(vals) + " |")
    sim = PAPER_VALUES["simulator"]
    out.append(f"\nSimulator data ({sim['reference']}): running-in "
               f"{_fmt(sim['running_in_rate'], RATE)} mm³/Mc, steady "
               f"{_fmt(sim['steady_rate'], RATE)} mm³/Mc.")
    return "\n".join(out)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("studies", nargs="+", help="LABEL=STUDY_DIR")
    ap.add_argument("--out", default="docs/reproduction.md")
    ap.add_argument("--preamble", default=None, help="a Markdown file put before the table")
    ap.add_argument("--discussion", default=None, help="a Markdown file put after the table")
    a = ap.parse_args()
    studies = {}
    for item in a.studies:
        label, _, path = item.partition("=")
        studies[label] = load_study(Path(path))
    parts = ["# The pre-worn study beside the paper", "",
             "Generated by `python scripts/reproduction_report.py` from the studies' "
             "`summary.json` (do not edit the table by hand).", ""]
    if a.preamble:
        parts += [Path(a.preamble).read_text().strip(), ""]
    parts += [table(studies), ""]
    if a.discussion:
        parts += [Path(a.discussion).read_text().strip(), ""]
    Path(a.out).write_text("\n".join(parts))
    print(f"wrote {a.out}")


if __name__ == "__main__":
    main()
