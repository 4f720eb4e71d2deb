"""A self-contained HTML report of a study (figures embedded, no server, no external files)."""

from __future__ import annotations

import base64
import html
from pathlib import Path

__all__ = ["study_report"]

_CSS = """
body{font-family:system-ui,Segoe UI,Helvetica,Arial,sans-serif;max-width:1100px;margin:2em auto;
color:#222;line-height:1.45}
h1{font-size:1.6em}h2{font-size:1.25em;border-bottom:1px solid #ccc;padding-bottom:.2em;
margin-top:2em}
table{border-collapse:collapse;margin:1em 0;font-size:.92em}
td,th{border:1px solid #bbb;padding:.3em .6em;text-align:right}
th{background:#f0f0f0}td:first-child,th:first-child{text-align:left}
.fail{color:#b00;font-weight:bold}.note{color:#555;font-size:.9em}
img{max-width:100%;border:1px solid #ddd;margin:.5em 0}
pre{background:#f7f7f7;padding:.8em;overflow-x:auto;font-size:.8em}
"""


def _img(path: Path) -> str:
    data = base64.b64encode(Path(path).read_bytes()).decode()
    return f'<img alt="{html.escape(Path(path).stem)}" src="data:image/png;base64,{data}">'


def _definitions(runs: dict, scenario: dict) -> str:
    """What the rates and the transition are (``studies.run_metrics``), which run is not
    steady at its end, and what h_min cannot go below (``scenario``: the TOML as a dict)."""
    h_b = scenario.get("wear", {}).get("boundary_film")
    out = ["<p class='note'>Rates are the cup + head wear volume per million cycles (Mc). "
           "Running-in rate: the first update's; steady-state rate: the mean over the last "
           "quarter of the updates; transition: the end of the first update after which every "
           "rate stays within 15 % of the steady rate."]
    for key, m in runs.items():
        name = m.get("label", key)
        ch = m.get("steady_window_change")
        if ch is not None and abs(ch) > 0.05:
            out.append(f" The {html.escape(name)} run's rate still changes by {100 * ch:+.0f} % "
                       "across that last quarter: it is not steady at the end, so its "
                       "steady-state rate and transition describe that window only.")
    if h_b:
        out.append(f" h<sub>min</sub> cannot fall below the boundary film h<sub>b</sub> = "
                   f"{h_b * 1e9:.3g} nm (as in the paper), so where the film reaches it at the "
                   "load peaks the agreement is by construction.")
    return "".join(out) + "</p>"


def _table(header, rows) -> str:
    out = ["<table><tr>" + "".join(f"<th>{html.escape(str(h))}</th>" for h in header) + "</tr>"]
    for r in rows:
        cells = []
        for v in r:
            cls = ' class="fail"' if v == "NO" else ""
            cells.append(f"<td{cls}>{html.escape(str(v))}</td>")
        out.append("<tr>" + "".join(cells) + "</tr>")
    return "\n".join(out) + "</table>"


def _rate(v) -> str:  # m³/cycle → mm³/Mc
    if isinstance(v, tuple | list):
        return "–".join(f"{x * 1e15:.3g}" for x in v)
    return "" if v is None else f"{v * 1e15:.3g}"


def _um(v) -> str:
    return "" if v is None else f"{v * 1e6:.3g}"


def _mc(v) -> str:
    return "" if v is None else f"{v / 1e6:.3g}"


#: what each figure shows, by its number (the headings the study gives are the titles)
CAPTIONS = {
    "Fig. 2": "The gait as the solver samples it: the load's components in the cup frame (N) "
              "and the head's angular velocity relative to the cup (rad/s) over one cycle.",
    "Fig. 3": "Accumulated wear volume of cup (hollow markers) and head (dashed) and their "
              "total against cycles, one panel per run; in the lubricated runs cup and head "
              "wear nearly the same volume, so the two curves overlap. A panel marked "
              "\u201cown scale\u201d wears far more than the others and has its own axis.",
    "Fig. 4": "Total (cup + head) wear rate of each update, in mm³ per million cycles (Mc), "
              "drawn over the update's cycles. Where the runs' median rates are more than 10× "
              "apart (the dry baseline beside the lubricated runs) the axis is logarithmic.",
    "Fig. 5": "Linear wear of the cup (left, cup frame) and of the head (right, head frame: "
              "the cup frame at t = 0) after the last update, and the depth along the "
              "section at φ = 90° + inclination (dashed line; the mesh column nearest it) at "
              "several cycle counts below. Cup and head share one colour scale and one depth axis.",
    "Fig. 6": "As Fig. 5 for this joint: the wear only, not the cup's machined departure "
              "from the sphere (the fitted Gaussian dimple of the pre-worn cup).",
    "Fig. 7": "Share of a cycle's wear (cup and head stacked) produced in each time step, "
              "first and last cycle; the red dots mark the cup's share at the cycle's two "
              "load peaks, the instants of Fig. 8 (as in the paper's Fig. 7b).",
    "Fig. 8": "Film thickness at the two load peaks of the last cycle; the white line is "
              "λ = h/R_a = 3: the surfaces wear only where the film is thinner (λ < 3).",
    "Fig. 9": "Cycle-averaged pressure and film on the medial–lateral section (θ = 90°), "
              "first and last cycle; the film on a log axis.",
}


def _numerics_table(scenario: dict) -> str:
    """The study's numerics beside the ``paper`` preset's (the paper's)."""
    import tomllib

    from .config import dump_scenario, preset

    mine = scenario.get("numerics", {})
    paper = tomllib.loads(dump_scenario(preset("paper")))["numerics"]

    def mesh(d):
        return f"{d.get('n_theta', '?')} × {d.get('n_phi', '?')}"

    def num(d, k):
        v = d.get(k, "")
        return f"{v:,}".replace(",", " ") if isinstance(v, int) else str(v)

    rows = [["cup mesh (θ × φ cells)", mesh(mine), mesh(paper)]]
    for key, label in (("steps_per_cycle", "time steps per gait cycle"),
                       ("cycles_per_update", "cycles per wear update"),
                       ("total_cycles", "total cycles"),
                       ("couette_scheme", "Couette scheme (1: first-order upwind, 2: second)"),
                       ("periodicity_tolerance", "periodicity tolerance")):
        rows.append([label, num(mine, key), num(paper, key)])
    return _table(["numerics", "this study", "the paper (preset paper)"], rows)


def study_report(summary: dict, figures: dict[str, Path], scenario_toml: str,
                 verification_rows=None, path: str | Path = "report.html") -> Path:
    """Write the report: scenario, fit, the study's numbers beside the paper's and the
    simulator's (Table 2), the figures, and the verification table."""
    import tomllib

    scenario = tomllib.loads(scenario_toml)
    runs = summary["runs"]
    paper = summary["paper"]
    sph = runs.get("spherical", {})
    pre = runs.get("preworn", {})
    fit = summary["fit"]
    parts = [f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>hipwear study</title>"
             f"<style>{_CSS}</style></head><body>",
             "<h1>Does a pre-worn cup wear less? — hipwear study</h1>",
             "<p class='note'>Spherical metal-on-metal joint against a cup machined to the "
             "Gaussian fit (Eq. 3) of its own worn geometry, same gait, fluid and wear law. "
             "Lubricated results depend on k<sub>w</sub> × cycles only: here "
             f"{summary['wear_coefficient_times_total_cycles']:.4g} m³/(N·m). "
             "The gait is a reconstruction of the ProSim cycle (the paper's Fig. 2 is not "
             "available), so trends and ratios are expected to hold more tightly than absolute "
             "rates.</p>"]
    parts.append("<h2>Numerics</h2>")
    parts.append(_numerics_table(scenario))
    parts.append("<h2>Fitted pre-worn geometry (Eq. 3)</h2>")
    parts.append(_table(
        ["quantity", "this study", "paper"],
        [["depth d (µm)", f"{fit['depth'] * 1e6:.3f}", "1.25"],
         ["σ (degree)", f"{fit['sigma_deg']:.2f}", "15"],
         ["centre θ₀, φ₀ (degree)", f"{fit['theta0_deg']:.1f}, {fit['phi0_deg']:.1f}",
          "contact at φ = 135°"],
         ["R² (area weighted)", f"{fit['r_squared']:.3f}", ""],
         ["rms residual (µm)", f"{fit['residual_rms'] * 1e6:.3g}", ""]]))
    ps, pp = paper["spherical"], paper["preworn"]
    red = summary["reductions"]
    rows = [
        ["running-in wear rate (mm³/Mc)", _rate(sph.get("running_in_rate")),
         _rate(ps["running_in_rate"]), _rate(pre.get("running_in_rate")),
         _rate(pp["running_in_rate"])],
        ["steady-state wear rate (mm³/Mc)", _rate(sph.get("steady_rate")),
         _rate(ps["steady_rate"]), _rate(pre.get("steady_rate")), _rate(pp["steady_rate"])],
        ["transition (Mc)", _mc(sph.get("transition_cycles")), _mc(ps["transition_cycles"]),
         _mc(pre.get("transition_cycles")), _mc(pp["transition_cycles"])],
        ["total wear at the end (mm³)", f"{sph.get('total_volume', 0) * 1e9:.4g}", "",
         f"{pre.get('total_volume', 0) * 1e9:.4g}", ""],
        ["max depth, cup (µm)", _um(sph.get("cup_max_depth")), _um(ps["cup_max_depth"]),
         _um(pre.get("cup_max_depth")), _um(pp["cup_max_depth"])],
        ["max depth, head (µm)", _um(sph.get("head_max_depth")), _um(ps["head_max_depth"]),
         _um(pre.get("head_max_depth")), _um(pp["head_max_depth"])],
        ["cup / head volume", f"{sph.get('cup_to_head_volume', 0):.3f}", "≈ 1.1",
         f"{pre.get('cup_to_head_volume', 0):.3f}", ""],
        ["contact centre φ (degree)", f"{sph.get('contact_phi_deg', 0):.1f}", "135",
         f"{pre.get('contact_phi_deg', 0):.1f}", ""],
        ["h_min at the load peaks, last cycle (nm)",
         ", ".join(f"{v * 1e9:.1f}" for v in sph.get("h_min_peaks_last_cycle", [])), "20, 20",
         ", ".join(f"{v * 1e9:.1f}" for v in pre.get("h_min_peaks_last_cycle", [])), "20, 20"],
    ]
    parts.append("<h2>The study's numbers beside the paper's</h2>")
    parts.append(_table(["quantity", "spherical (this study)", "spherical (paper)",
                         "pre-worn (this study)", "pre-worn (paper)"], rows))
    parts.append(_definitions(runs, scenario))
    parts.append(_table(
        ["reduction by the pre-worn cup", "this study", "paper"],
        [["total wear", f"{100 * red['total']:.0f} %", "≈ 50 %"],
         ["steady-state wear rate", f"{100 * red['steady']:.0f} %", "≈ 40 %"],
         ["running-in wear rate", f"{100 * red['running_in']:.0f} %", ""],
         ["pre-worn cup loses its running-in stage",
          "yes" if summary["preworn_loses_running_in"] else "no", "yes (transition by 0.25 Mc)"]]))
    sim = paper["simulator"]
    parts.append("<h2>Against the hip simulator (the paper's Table 2)</h2>")
    others = [(k, v) for k, v in runs.items() if k not in ("spherical", "preworn")]
    if "dry" in runs:
        dry = runs["dry"]
        parts.append(
            "<p class='note'>dry Archard: the spherical joint's surfaces and gait worn by "
            "k<sub>w</sub> p |v| with no film (the literature's dry-contact baseline): "
            f"{dry.get('total_volume', 0) * 1e9:.4g} mm³ at the end, max depth "
            f"{_um(dry.get('cup_max_depth'))} / {_um(dry.get('head_max_depth'))} µm (cup / "
            "head). Its rate has no running-in stage, so its \u201crunning-in\u201d is only "
            "its first update's.</p>")
    parts.append(_table(
        ["", "Al-Hajjar et al. 2013 (simulator)", "paper (spherical)", "this study (spherical)"]
        + [v.get("label", k) for k, v in others],
        [["running-in rate (mm³/Mc)", _rate(sim["running_in_rate"]),
          _rate(ps["running_in_rate"]), _rate(sph.get("running_in_rate"))]
         + [_rate(v.get("running_in_rate")) for _, v in others],
         ["steady-state rate (mm³/Mc)", _rate(sim["steady_rate"]), "0.05–0.08",
          _rate(sph.get("steady_rate"))] + [_rate(v.get("steady_rate")) for _, v in others]]))
    parts.append("<h2>Figures</h2>")
    for caption, p in figures.items():
        if Path(p).exists():
            text = CAPTIONS.get(caption.split(" –")[0].strip(), "")
            parts.append(f"<h3>{html.escape(caption)}</h3>{_img(p)}"
                         + (f"<p class='note'>{html.escape(text)}</p>" if text else ""))
    if verification_rows is not None:
        from .verification import rows_to_table

        header, *body = rows_to_table(verification_rows)
        n_fail = sum(not r.passed for r in verification_rows)
        parts.append(f"<h2>Verification (hipwear verify): {len(body) - n_fail} passed, "
                     f"{n_fail} failed</h2>")
        parts.append(_table(header, body))
    parts.append("<h2>Scenario</h2><pre>" + html.escape(scenario_toml) + "</pre>")
    parts.append("</body></html>")
    path = Path(path)
    path.write_text("\n".join(parts), encoding="utf-8")
    return path
