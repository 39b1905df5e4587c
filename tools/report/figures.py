"""The report's figures (matplotlib, Agg backend): one function per figure, each writing a PNG.

Every function takes study results (see :mod:`tools.report.studies`) and the output folder and
returns the PNG's path. Only plotting glue is written here.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.figure import Figure

from bridge.protocol import CORNERS

OUT_NAMES = ("az (m/s^2)", "pitch rate q (rad/s)", "roll rate p (rad/s)")
IN_NAMES = ("q1", "q2", "q3", "q4", "F1", "F2", "F3", "F4")
R = dict[str, Any]


def _save(fig: Figure, out: Path, name: str) -> Path:
    out.mkdir(parents=True, exist_ok=True)
    path = out / f"{name}.png"
    fig.savefig(path, dpi=80)
    plt.close(fig)
    return path


def fig04_excitation(art: R, out: Path) -> Path:
    """Fig. 4: the excitation (one multisine period) in time and frequency."""
    ex = art["excitation"]
    fig, ax = plt.subplots(2, 2, figsize=(11, 6))
    for j, (lo, lab) in enumerate(((0, "post velocity (m/s)"), (4, "actuator force (N)"))):
        for i in range(4):
            ax[0, j].plot(ex["t"], ex["u"][:, lo + i], lw=0.6, label=IN_NAMES[lo + i])
            amp = ex["spec_u"][:, lo + i]
            sel = amp > 1e-6 * amp.max()  # the excited lines (the rest is rounding noise)
            ax[1, j].loglog(ex["freqs"][sel], amp[sel], ".", ms=2)
        ax[0, j].set(xlabel="t (s)", ylabel=lab, title=f"{lab.split(' (')[0]}, one period")
        ax[0, j].legend(fontsize=7, ncol=4)
        ax[1, j].set(xlabel="f (Hz)", ylabel="amplitude (excited lines)")
    fig.tight_layout()
    return _save(fig, out, "fig04_excitation")


def fig05_imu(art: R, out: Path) -> Path:
    """Fig. 5: the IMU outputs during the campaign, time and frequency, with the noise floor.

    The spectra are single-sided amplitudes in the output's unit, without the DC bin (the mean
    is removed, so it holds only rounding noise), on a y range from a third of the noise floor
    at rest to twice the largest response line.
    """
    ex = art["excitation"]
    f = ex["freqs"]
    pos = f > 0
    fig, ax = plt.subplots(2, 3, figsize=(13, 6.5))
    for i, name in enumerate(OUT_NAMES):
        unit = name[name.index("(") + 1:-1]
        ax[0, i].plot(ex["t"], ex["y"][:, i], lw=0.5)
        ax[0, i].set(xlabel="t (s)", ylabel=name, title=f"{name.split(' (')[0]}, one period")
        resp, noise = ex["spec_y"][pos, i], ex["spec_noise"][pos, i]
        ax[1, i].semilogy(f[pos], resp, lw=0.5, label="response")
        ax[1, i].semilogy(f[pos], noise, lw=0.5, label="noise (at rest)")
        floor = np.percentile(noise[noise > 0], 1) if np.any(noise > 0) else resp.min()
        ax[1, i].set(xlabel="f (Hz)", ylabel=f"amplitude ({unit})",
                     xlim=(0, 1.2 * ex["band_hz"][1]), ylim=(floor / 3.0, 2.0 * resp.max()))
        ax[1, i].legend(fontsize=8)
    fig.suptitle("Fig. 5: IMU outputs of the campaign and their single-sided amplitude spectra")
    fig.tight_layout()
    return _save(fig, out, "fig05_imu")


#: unit of each input of the FRFs (posts: velocity; actuators: force) and of each output
IN_UNITS = ("m/s",) * 4 + ("N",) * 4
OUT_SHORT = ("az", "q", "p")
OUT_UNITS = ("m/s^2", "rad/s", "rad/s")


def _db(h: Any) -> Any:
    with np.errstate(divide="ignore"):
        return 20.0 * np.log10(np.abs(h))


def _wrap(h: Any) -> Any:
    """Phase of ``h`` in degrees, wrapped to [-180, 180)."""
    return (np.degrees(np.angle(h)) + 180.0) % 360.0 - 180.0


def _wrapped_deg(h: Any) -> Any:
    """:func:`_wrap` with NaN inserted where the phase wraps (so no vertical line is drawn
    across the panel); returns the phase and the indices of the wraps."""
    ph = _wrap(h)
    jumps = np.flatnonzero(np.abs(np.diff(ph)) > 180.0)
    return np.insert(ph, jumps + 1, np.nan) if jumps.size else ph, jumps


def _with_breaks(x: Any, jumps: Any) -> Any:
    return np.insert(x, jumps + 1, np.nan) if jumps.size else x


def _bode(grey: R, black: R, out: Path, inputs: range, name: str, title: str) -> Path:
    """Bode plots of the paths from ``inputs`` to the three outputs: per output a magnitude
    row (dB re 1 output unit per input unit) over a phase row (degrees, every curve wrapped
    into [-180, 180), so curves that agree overlap); one column per corner."""
    f, fd = grey["freqs"], grey["freqs_dense"]
    curves = [("true", grey["H_true"], dict(color="k", ls="-", lw=1.2)),
              ("grey-box fit", grey["H_identified"], dict(color="C1", ls="-", lw=1.0)),
              ("black-box full fit", black.get("H_full"), dict(color="C2", ls="--", lw=1.0)),
              ("black-box reduced", black["H_identified"], dict(color="C3", ls=":", lw=1.2))]
    cols = list(inputs)
    fig, ax = plt.subplots(6, len(cols), figsize=(4.0 * len(cols), 15), sharex=True,
                           gridspec_kw={"height_ratios": [3, 2] * 3})
    for i in range(3):
        for c, j in enumerate(cols):
            am, ap = ax[2 * i, c], ax[2 * i + 1, c]
            est = grey["H"][:, i, j]
            sel = np.isfinite(est)
            am.semilogx(f[sel], _db(est[sel]), ".", ms=2.5, color="0.55", label="estimated")
            ap.semilogx(f[sel], _wrap(est[sel]), ".", ms=2.5, color="0.55")
            for lab, H, style in curves:
                if H is None:
                    continue
                am.semilogx(fd, _db(H[:, i, j]), label=lab, **style)
                ph, jumps = _wrapped_deg(H[:, i, j])
                ap.semilogx(_with_breaks(fd, jumps), ph, **style)
            ref = _db(grey["H_true"][:, i, j])
            am.set_ylim(np.nanmin(ref) - 15.0, np.nanmax(ref) + 10.0)
            ap.set_ylim(-180.0, 180.0)
            ap.set_yticks([-180, -90, 0, 90, 180])
            for a in (am, ap):
                a.grid(True, which="both", alpha=0.3)
                a.tick_params(labelsize=9)
            if i == 0:
                am.set_title(f"from {IN_NAMES[j]} ({CORNERS[j % 4]}, {IN_UNITS[j]})", fontsize=11)
            if c == 0:
                unit = f"({OUT_UNITS[i]})/({IN_UNITS[j]})"
                am.set_ylabel(f"{OUT_SHORT[i]}: |H| (dB re 1 {unit})", fontsize=10)
                ap.set_ylabel(f"{OUT_SHORT[i]}: phase (deg)", fontsize=10)
    for c in range(len(cols)):
        ax[-1, c].set_xlabel("f (Hz)", fontsize=10)
    handles, labels = ax[0, 0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="upper center", ncol=len(labels), fontsize=10,
               bbox_to_anchor=(0.5, 0.965))
    fig.suptitle(title, fontsize=13)
    fig.tight_layout(rect=(0, 0, 1, 0.95))
    return _save(fig, out, name)


def _coherence(grey: R, out: Path) -> Path:
    f = grey["freqs"]
    fig, ax = plt.subplots(3, 8, figsize=(20, 8), sharex=True, sharey=True)
    for i in range(3):
        for j in range(8):
            a = ax[i, j]
            sel = np.isfinite(grey["coherence"][:, i, j])
            a.semilogx(f[sel], grey["coherence"][sel, i, j], ".", ms=2.5)
            a.set_ylim(0, 1.05)
            a.grid(True, which="both", alpha=0.3)
            a.tick_params(labelsize=9)
            if i == 0:
                a.set_title(f"from {IN_NAMES[j]} ({CORNERS[j % 4]})", fontsize=10)
            if j == 0:
                a.set_ylabel(f"to {OUT_SHORT[i]}: coherence (1)", fontsize=10)
            if i == 2:
                a.set_xlabel("f (Hz)", fontsize=10)
    fig.suptitle("Fig. 6c: coherence of the 24 estimated FRFs (1 = output fully explained by "
                 "the inputs)", fontsize=13)
    fig.tight_layout(rect=(0, 0, 1, 0.96))
    return _save(fig, out, "fig06_coherence")


def fig06_frfs(grey: R, black: R, out: Path) -> list[Path]:
    """Fig. 6: Bode plots of the 24 paths (road inputs, then actuator forces) with the models
    on top, and the coherence of the estimates."""
    return [_bode(grey, black, out, range(0, 4), "fig06_bode_road",
                  "Fig. 6a: FRFs from the wheel-post velocities q1-q4 to the IMU outputs"),
            _bode(grey, black, out, range(4, 8), "fig06_bode_force",
                  "Fig. 6b: FRFs from the actuator forces F1-F4 to the IMU outputs"),
            _coherence(grey, out)]


def fig07_poles(grey: R, black: R, out: Path) -> Path:
    """Fig. 7: poles in the z-plane (black-box full/reduced, grey-box, true)."""
    fig, ax = plt.subplots(1, 2, figsize=(11, 5))
    th = np.linspace(0, 2 * np.pi, 400)
    for a, zoom in zip(ax, (False, True), strict=True):
        a.plot(np.cos(th), np.sin(th), "k-", lw=0.5)
        for lab, p, m in (("black-box full fit", black.get("poles_full"), "C2x"),
                          ("black-box reduced", black["poles_identified"], "C3+"),
                          ("grey-box", grey["poles_identified"], "C1o"),
                          ("true", grey["poles_true"], "k.")):
            if p is not None:
                a.plot(np.real(p), np.imag(p), m, ms=6, mfc="none", label=lab)
        if zoom:
            a.set(xlim=(0.97, 1.001), ylim=(-0.005, 0.15), title="near z = 1")
        else:
            a.set(aspect="equal", title="z-plane")
        a.legend(fontsize=7)
    fig.tight_layout()
    return _save(fig, out, "fig07_poles")


def fig08_hsv(black: R, out: Path) -> Path:
    """Fig. 8: Hankel singular values of the black-box full fit with the cut."""
    h = black["hsv"]
    fig, ax = plt.subplots(figsize=(7, 4))
    ax.semilogy(np.arange(1, h.size + 1), h, "o-", ms=3)
    ax.axvline(black["order"] + 0.5, color="r", ls="--", label=f"cut: {black['order']} states")
    ax.set(xlabel="state", ylabel="Hankel singular value", title="Fig. 8")
    ax.legend()
    fig.tight_layout()
    return _save(fig, out, "fig08_hsv")


def fig11_validation(grey: R, black: R, out: Path) -> Path:
    """Fig. 11: open-loop validation on the bumpy road, identified vs true, with fit %."""
    g, b = grey["validation"], black["validation"]
    fig, ax = plt.subplots(3, 1, figsize=(10, 8), sharex=True)
    for i in range(3):
        ax[i].plot(g["t"], g["truth"][:, i], "k-", lw=1, label="true")
        ax[i].plot(g["t"], g["identified"][:, i], "C1--", lw=1,
                   label=f"grey-box (fit {g['fit_percent'][i]:.1f}%)")
        ax[i].plot(b["t"], b["identified"][:, i], "C3:", lw=1,
                   label=f"black-box (fit {b['fit_percent'][i]:.1f}%)")
        ax[i].set_ylabel(OUT_NAMES[i])
        ax[i].legend(fontsize=7)
    ax[2].set_xlabel("t (s)")
    fig.tight_layout()
    return _save(fig, out, "fig11_validation")


def fig12_observer(obs: R, out: Path) -> Path:
    """Fig. 12: observer from a wrong initial state: outputs and the initial-error decay."""
    t = obs["t"]
    fig, ax = plt.subplots(4, 1, figsize=(10, 9), sharex=True)
    for i in range(3):
        ax[i].plot(t, obs["truth"][:, i], "k-", lw=1, label="true")
        ax[i].plot(t, obs["estimate_wrong_start"][:, i], "C1--", lw=1,
                   label="estimate from a wrong initial state")
        ax[i].set_ylabel(OUT_NAMES[i])
    ax[0].legend(fontsize=7)
    ax[3].semilogy(t, obs["initial_error_ratio"], label="state error / initial")
    ax[3].semilogy(t, obs["output_error_ratio"], label="output error / peak output")
    ax[3].axhline(0.05, color="r", ls="--", lw=0.8, label="5%")
    ax[3].set(xlabel="t (s)", ylabel="ratio")
    ax[3].legend(fontsize=7)
    fig.tight_layout()
    return _save(fig, out, "fig12_observer")


def fig13_cg(obs: R, out: Path) -> Path:
    """Fig. 13: observer error and its distribution at each CG shift."""
    fig, ax = plt.subplots(2, 3, figsize=(14, 7))
    t = obs["t"][::2]
    for key, s in obs["shifts"].items():
        lab = f"{100 * s['shift']:g}%"
        for i in range(3):
            e = s["error"][:, i]
            ax[0, i].plot(t[:e.size], e, lw=0.5, label=lab)
            ax[1, i].hist(e, bins=60, density=True, histtype="step", label=lab)
            ax[0, i].set(title=f"error {OUT_NAMES[i]}", xlabel="t (s)")
            ax[1, i].set(xlabel="error", ylabel="density")
        del key
    ax[0, 0].legend(fontsize=7, title="CG shift")
    fig.tight_layout()
    return _save(fig, out, "fig13_cg_shift")


def fig_road(entries: dict[str, R], name: str, title: str, out: Path) -> Path:
    """Fig. 14/15: accelerations, deflections and tyre loads, passive vs active."""
    base = entries["grey-box"]
    tp = base["trace_passive"]
    fig, ax = plt.subplots(3, 3, figsize=(14, 9), sharex=True)
    series = [("passive", tp, "0.5")]
    series += [(k, e["trace_active"], c) for (k, e), c in zip(entries.items(), ("C1", "C3"),
                                                              strict=False)]
    for lab, tr, c in series:
        ax[0, 0].plot(tr["t"], tr["az"], color=c, lw=0.7, label=lab)
        ax[0, 1].plot(tr["t"], tr["acc"][:, 0], color=c, lw=0.7)
        ax[0, 2].plot(tr["t"], tr["acc"][:, 1], color=c, lw=0.7)
        for i, ci in enumerate((0, 3)):
            ax[1, i].plot(tr["t"], tr["mu"][:, ci], color=c, lw=0.7)
            ax[2, i].plot(tr["t"], tr["eta"][:, ci], color=c, lw=0.7)
        ax[1, 2].plot(tr["t"], tr["forces"][:, 0] / 1e3, color=c, lw=0.7)
        ax[2, 2].plot(tr["t"], tr["forces"][:, 3] / 1e3, color=c, lw=0.7)
    labels = [["z''_m (m/s^2)", "theta'' (rad/s^2)", "phi'' (rad/s^2)"],
              ["mu1 (FL)", "mu4 (RR)", "F1 (kN)"], ["eta1 (FL)", "eta4 (RR)", "F4 (kN)"]]
    for i in range(3):
        for j in range(3):
            ax[i, j].set_ylabel(labels[i][j])
    for j in range(3):
        ax[2, j].set_xlabel("t (s)")
    ax[0, 0].legend(fontsize=7)
    fig.suptitle(title)
    fig.tight_layout()
    return _save(fig, out, name)


def fig16_speeds(rows: list[list[Any]], columns: list[str], out: Path) -> Path:
    """Fig. 16: RMS active/passive against speed (rows of the speeds table)."""
    fig, ax = plt.subplots(figsize=(8, 5))
    for route, style in (("grey-box", "-o"), ("black-box", "--s")):
        rs = [r for r in rows if r[0].endswith(route)]
        v = [float(r[0].split()[0]) for r in rs]
        for j, name in enumerate(columns[1:5], start=1):
            ax.plot(v, [r[j] for r in rs], style, ms=4, color=f"C{j}", label=f"{name} {route}")
    ax.set(xlabel="speed (m/s)", ylabel="RMS active / passive", title="Fig. 16, bumpy road")
    ax.legend(fontsize=7, ncol=2)
    fig.tight_layout()
    return _save(fig, out, "fig16_speeds")


def fig_bars(table: dict[str, Any], name: str, out: Path) -> Path:
    """A grouped bar chart of a ratio table (ISO classes, vehicles, robustness)."""
    rows, cols = table["rows"], table["columns"][1:8]
    fig, ax = plt.subplots(figsize=(11, 4.5))
    width = 0.8 / max(len(rows), 1)
    for k, r in enumerate(rows):
        vals = [np.nan if v is None else v for v in r[1:8]]
        ax.bar(np.arange(len(cols)) + k * width, vals, width, label=r[0])
    ax.set_xticks(np.arange(len(cols)) + 0.4 - width / 2, cols)
    ax.set(ylabel="RMS active / passive", title=table["title"])
    ax.legend(fontsize=6, ncol=2)
    fig.tight_layout()
    return _save(fig, out, name)
