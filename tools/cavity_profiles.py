"""The cavity's window-averaged centrelines against Ghia, Ghia & Shin (1982), and its energy.

    .venv/bin/python tools/cavity_profiles.py RESULT.h5 [MORE.h5 ...] [-o figures/cavity]

Each RESULT.h5 is a ``scene = "cavity"`` campaign's file (e.g.
campaigns/viscous_cavity_morris.toml), all at one Reynolds number (several files: one per
operator, say): u along x = 1/2 against y (Table I) and v along y = 1/2 against x (Table
II), each case a line (its n and operator), Ghia's points as markers, written to ``-o``
.png/.pdf/.json; and ``-o``_energy, the normalised kinetic energy E(t) = Σ_f
m|v_f|²/(ρ₀U²L²) = KE/(½ρ₀U²L²) of every case against t U/L (the figure of Basa, Quinlan &
Lastiwka 2008, Int. J. Numer. Meth. Fluids 60, 1127, for the uncorrected and the first-
order-consistent operators), its steady time marked.
"""

import argparse

from sphstudy.analysis.plots import series_figure
from sphstudy.analysis.reduce import load_rows
from sphstudy.dynamics.ghia import GHIA_U, GHIA_V, GHIA_X, GHIA_Y


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("result", nargs="+")
    parser.add_argument("-o", "--output", default="figures/cavity")
    args = parser.parse_args(argv)
    rows = sorted((r for path in args.result for r in load_rows(path) if r["status"] == "ok"),
                  key=lambda r: (r["operator"], r["geometry"]["n"]))  # fmt: skip
    reynolds = {int(r["reynolds"]) for r in rows}
    if len(reynolds) != 1:
        raise SystemExit(f"one Reynolds number per figure; the file holds {sorted(reynolds)}")
    (re,) = reynolds
    series = []
    for r in rows:
        label = f"n = {r['geometry']['n']}, {r['operator']}"
        series.append({"label": label, "x": list(GHIA_Y), "y": r["metrics"]["u_centreline"],
                       "style": "line", "panel": "u on x = 1/2, against y"})
        series.append({"label": label, "x": list(GHIA_X), "y": r["metrics"]["v_centreline"],
                       "style": "line", "panel": "v on y = 1/2, against x"})
    series.append({"label": "Ghia et al. (1982)", "x": list(GHIA_Y), "y": list(GHIA_U[re]),
                   "style": "markers", "panel": "u on x = 1/2, against y"})
    series.append({"label": "Ghia et al. (1982)", "x": list(GHIA_X), "y": list(GHIA_V[re]),
                   "style": "markers", "panel": "v on y = 1/2, against x", "legend": False})
    paths = series_figure(series, args.output, "y or x (L)", "velocity (U)", log_x=False,
                          log_y=False, invert_x=False,
                          title=f"lid-driven cavity, Re = {re}: centrelines averaged over the "
                                "steady rule's last window, against Ghia, Ghia & Shin (1982)")
    energy = []
    for r in rows:
        label = f"n = {r['geometry']['n']}, {r['operator']}"
        energy.append({"label": label, "x": r["metrics"]["times"],
                       "y": r["metrics"]["kinetic_energy"], "style": "line"})
        if r["metrics"]["steady"]:
            at = r["metrics"]["times"].index(r["metrics"]["steady_time"])
            energy.append({"label": f"{label}, steady", "x": [r["metrics"]["steady_time"]],
                           "y": [r["metrics"]["kinetic_energy"][at]], "style": "markers",
                           "colour_of": label, "legend": False})
    paths += series_figure(energy, f"{args.output}_energy", "t (L/U)",
                           "E = Σ m|v|² / (ρ₀U²L²)", log_x=False, log_y=False,
                           invert_x=False,
                           title=f"cavity, Re = {re}: kinetic energy (marker: steady)")
    print("\n".join(str(p) for p in paths))


if __name__ == "__main__":
    main()
