"""The study report (hipwear.report): what it states beside its numbers."""


def test_the_report_states_its_numerics_definitions_and_an_unsteady_end(tmp_path):
    # report.study_report on a synthetic summary: the numerics beside the paper preset's,
    # the rate definitions, a run whose rate still moves over its last quarter flagged, the
    # boundary-film floor of h_min, and a caption under each figure
    import re

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from hipwear.config import dump_scenario, preset
    from hipwear.report import study_report
    from hipwear.studies import PAPER_VALUES

    run = {"running_in_rate": 4e-16, "steady_rate": 5e-17, "transition_cycles": 1.4e6,
           "total_volume": 2e-10, "cup_max_depth": 1e-6, "head_max_depth": 8e-7,
           "cup_to_head_volume": 1.0008, "contact_phi_deg": 134.8,
           "h_min_peaks_last_cycle": [1.04e-7, 2e-8]}
    summary = {"runs": {"spherical": {**run, "label": "spherical",
                                      "steady_window_change": -0.17},
                        "preworn": {**run, "label": "pre-worn", "steady_window_change": 0.01,
                                    "cup_max_depth": 3.16e-7},
                        "dry": {**run, "label": "dry Archard", "steady_window_change": 0.3,
                                "total_volume": 3.3e-9}},
               "paper": PAPER_VALUES, "wear_coefficient_times_total_cycles": 4e-11,
               "reductions": {"total": 0.5, "steady": 0.4, "running_in": 0.8},
               "preworn_loses_running_in": True,
               "fit": {"depth": 1.7e-6, "sigma_deg": 14.3, "theta0_deg": 90.2,
                       "phi0_deg": 134.8, "r_squared": 0.96, "residual_rms": 5.6e-8}}
    fig, ax = plt.subplots()
    ax.plot([0, 1])
    png = tmp_path / "f.png"
    fig.savefig(png)
    plt.close(fig)
    path = study_report(summary, {"Fig. 3 – accumulated wear of cup and head": png},
                        dump_scenario(preset("quick")), path=tmp_path / "r.html")
    text = re.sub(r"<[^>]+>", " ", path.read_text())
    assert re.search(r"cup mesh \(θ × φ cells\)\s+48 × 48\s+256 × 256", text)
    assert "Running-in rate: the first update's" in text
    assert "The spherical run's rate still changes by -17 %" in text
    assert "pre-worn run's rate still" not in text  # 1 %: steady enough
    # the runs are read by their keys and named by their labels
    assert "The dry Archard run's rate still changes by +30 %" in text
    assert "3.3 mm³ at the end" in text  # the dry run's note
    assert "0.316" in text  # the pre-worn cup's depth in the comparison table
    assert "boundary film h" in text and "= 20 nm" in text
    assert "hollow markers" in text  # Fig. 3's caption
    assert "1.001" in text  # cup / head volume to three decimals
