"""The paper's figures from any run (matplotlib, non-interactive): each function returns a Figure.

==========  =====================================================================
Fig. 1a     smoothed -C_Z vs alpha of a stall maneuver
Fig. 1b     measured and smoothed yaw angular acceleration of that stall
Figs. 2-4   static C_L, C_D, C_m vs alpha per beta band (subspace means)
Fig. 5      C_m_q and C_m_de vs alpha with 1-sigma bars; dashed where a subspace's
            term is insignificant (the multi-subspace trend joins its neighbours)
Figs. 6, 7, 9   static C_Y, C_l, C_n vs beta per alpha band
Fig. 8      C_l_p vs alpha with 1-sigma bars
Fig. 10     measured and predicted a_z and q_dot of a stall (validation)
==========  =====================================================================

Saving them is :func:`ebm.io.write_figures`' job.
"""
from __future__ import annotations

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from .dynamics import DynamicsParams, angular_acceleration  # noqa: E402

__all__ = ["paper_figures", "stall_maneuver"]

_DEG = 180.0 / np.pi



def _legend(ax, **kw) -> None:
    """A legend where the axes have labelled artists (none on a model without fits: no empty-legend warning)."""
    if ax.get_legend_handles_labels()[0]:
        ax.legend(**kw)

def stall_maneuver(result):
    """The smoothed stall to show: the maneuver named 'stall' reaching the highest alpha (else the highest alpha)."""
    def peak(sh):
        u, _, w = sh.x[:, sh.layout.VEL].T
        return float(np.max(np.arctan2(w, u)))

    stalls = [sh for sh in result.smoothed if "stall" in sh.name] or list(result.smoothed)
    return max(stalls, key=peak)


def _means(parts, sid, name, min_samples):
    """(mean of ``name``, standard error of that mean) over a subspace's samples; None below ``min_samples``."""
    ss = parts.get(sid)
    if ss is None or ss.n < min_samples:
        return None
    v = np.asarray(ss.data[name])
    return v.mean(), v.std(ddof=1) / np.sqrt(v.size)


def _static_vs(model, parts, coef, along, rows, ylabel, title):
    """Subspace means of ``coef`` (1 standard error) against the mean of ``along`` in each band of the other angle."""
    g = model.grid
    n_b, n_a = g.shape
    fig, ax = plt.subplots(figsize=(6.4, 4.4))
    for k in rows:
        pts = []
        for other in range(n_a if along == "alpha" else n_b):
            i, j = (k, other) if along == "alpha" else (other, k)
            sid = g.subspace_id(i, j)
            m = _means(parts, sid, coef, model.config.min_samples)
            if m is not None:
                pts.append((float(np.mean(parts[sid].data[along])), *m))
        if not pts:
            continue
        label = (f"|beta| {g.beta_edges[k] * _DEG:g}-{g.beta_edges[k + 1] * _DEG:g} deg" if along == "alpha"
                 else f"alpha {g.alpha_edges[k] * _DEG:g}-{g.alpha_edges[k + 1] * _DEG:g} deg")
        x, y, e = (np.array(v) for v in zip(*pts))
        ax.errorbar(x * _DEG, y, yerr=e, marker="o", ms=3, capsize=2, label=label)
    ax.set_xlabel(f"{'alpha' if along == 'alpha' else '|beta|'} [deg]")
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(alpha=0.3)
    _legend(ax, fontsize=7)
    fig.tight_layout()
    return fig


def _derivative_vs_alpha(model, parts, coef, term, ax):
    g = model.grid
    n_b, n_a = g.shape
    for i in range(n_b):
        xs, ys, es, sig, ok = [], [], [], [], []
        for j in range(n_a):
            sid = g.subspace_id(i, j)
            fit = model.fit(sid, coef)
            if fit is None or fit.status != "fitted":
                continue
            t = fit.term(term)
            xs.append(float(np.mean(parts[sid].data["alpha"])))
            ys.append(t.value if t is not None else np.nan)
            es.append(t.se if t is not None else 0.0)
            sig.append(t is not None)
            ok.append(fit.adequate)
        if not xs:
            continue
        x, y, e, s = np.array(xs) * _DEG, np.array(ys), np.array(es), np.array(sig)
        line = ax.errorbar(x[s], y[s], yerr=e[s], marker="o", ms=3, capsize=2, ls="-",
                           label=f"|beta| {g.beta_edges[i] * _DEG:g}-{g.beta_edges[i + 1] * _DEG:g} deg")
        # the multi-subspace trend: dashed across subspaces where the term is insignificant,
        # joining the significant neighbours on either side (not extended beyond them)
        sig_idx = np.flatnonzero(s)
        for k0, k1 in zip(sig_idx[:-1], sig_idx[1:]):
            if k1 - k0 > 1:
                ax.plot([x[k0], x[k1]], [y[k0], y[k1]], ls="--", color=line[0].get_color(), lw=0.8)
        # open markers: the fit shows lack of fit, its derivative is an average over the subspace
        bad = s & ~np.array(ok)
        if bad.any():
            ax.plot(x[bad], y[bad], ls="none", marker="o", ms=5, mfc="white", mec=line[0].get_color())


def _fig5(model, parts):
    fig, axes = plt.subplots(2, 1, figsize=(6.4, 6.4), sharex=True)
    _derivative_vs_alpha(model, parts, "Cm", "q_hat", axes[0])
    axes[0].set_ylabel("Cm_q [1/rad]")
    axes[0].set_title("Pitch damping and control derivatives\n(1-sigma bars; dashed: term insignificant; "
                      "open: lack of fit)", fontsize=9)
    _derivative_vs_alpha(model, parts, "Cm", "de", axes[1])
    axes[1].set_ylabel("Cm_de [1/rad]")
    axes[1].set_xlabel("alpha [deg]")
    for ax in axes:
        ax.grid(alpha=0.3)
        _legend(ax, fontsize=6)
    fig.tight_layout()
    return fig


def _fig8(model, parts):
    fig, ax = plt.subplots(figsize=(6.4, 4.4))
    _derivative_vs_alpha(model, parts, "Cl", "p_hat", ax)
    ax.axhline(0.0, color="k", lw=0.6)
    ax.set_xlabel("alpha [deg]")
    ax.set_ylabel("Cl_p [1/rad]")
    ax.set_title("Roll damping Cl_p vs alpha (positive: autorotation; open: lack of fit)", fontsize=9)
    ax.grid(alpha=0.3)
    _legend(ax, fontsize=7)
    fig.tight_layout()
    return fig


def _fig1(result, aircraft):
    sh = stall_maneuver(result)
    ch = next(h for h in result.histories if h.maneuver == sh.name)
    fig_a, ax = plt.subplots(figsize=(6.4, 4.4))
    ax.plot(ch["alpha"] * _DEG, -ch["CZ"], lw=0.8)
    ax.set_xlabel("alpha [deg]")
    ax.set_ylabel("-CZ [-]")
    ax.set_title(f"Smoothed -CZ vs alpha, {sh.name}")
    ax.grid(alpha=0.3)
    fig_a.tight_layout()
    fig_b, ax = plt.subplots(figsize=(6.4, 3.6))
    rdot = angular_acceleration(sh.x, DynamicsParams.from_aircraft(aircraft, sh.layout))[:, 2]
    if "rdot" in sh.maneuver:
        ax.plot(sh.t, sh.maneuver["rdot"], lw=0.6, label="measured")
    ax.plot(sh.t, rdot, lw=1.0, label="smoothed")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("r_dot [rad/s^2]")
    ax.set_title(f"Yaw angular acceleration, {sh.name}")
    ax.grid(alpha=0.3)
    _legend(ax, fontsize=7)
    fig_b.tight_layout()
    return fig_a, fig_b


def _fig10(result):
    held = [v.maneuver for v in result.validation if v.held_out and "stall" in v.maneuver]
    name = held[0] if held else stall_maneuver(result).name
    sim = next(s for s in result.simulations if s.name == name)
    sh = next(s for s in result.smoothed if s.name == name)
    channels = [c for c in ("az", "qdot") if c in sim.channels]
    fig, axes = plt.subplots(len(channels), 1, figsize=(6.4, 2.8 * len(channels)), sharex=True, squeeze=False)
    units = {"az": "m/s^2", "qdot": "rad/s^2"}
    for ax, c in zip(axes[:, 0], channels):
        ax.plot(sh.t, sh.maneuver[c], lw=0.7, label="measured")
        ax.plot(sim.t, sim.y[:, sim.channels.index(c)], lw=1.0, label="predicted")
        ax.set_ylabel(f"{c} [{units[c]}]")
        ax.grid(alpha=0.3)
        _legend(ax, fontsize=7)
    axes[-1, 0].set_xlabel("t [s]")
    axes[0, 0].set_title(f"Model validation, {name}" + (" (held out)" if held else ""))
    fig.tight_layout()
    return fig


def paper_figures(result) -> dict:
    """{file stem: Figure} of the paper's set for a :class:`~ebm.pipeline.RunResult`."""
    model, parts, ac = result.model, result.subspaces, result.aircraft
    n_b, n_a = model.grid.shape
    a_rows = sorted({0, n_a // 3, (2 * n_a) // 3, n_a - 1})
    figs = {}
    figs["fig01a_CZ_vs_alpha_stall"], figs["fig01b_yaw_acceleration"] = _fig1(result, ac)
    figs["fig02_CL_vs_alpha"] = _static_vs(model, parts, "CL", "alpha", range(n_b), "CL [-]", "Static CL vs alpha (subspace means)")
    figs["fig03_CD_vs_alpha"] = _static_vs(model, parts, "CD", "alpha", range(n_b), "CD [-]", "Static CD vs alpha (subspace means)")
    figs["fig04_Cm_vs_alpha"] = _static_vs(model, parts, "Cm", "alpha", range(n_b), "Cm [-]", "Static Cm vs alpha (subspace means)")
    figs["fig05_Cmq_Cmde_vs_alpha"] = _fig5(model, parts)
    figs["fig06_CY_vs_beta"] = _static_vs(model, parts, "CY", "beta", a_rows, "CY [-]", "Static CY vs beta (subspace means)")
    figs["fig07_Cl_vs_beta"] = _static_vs(model, parts, "Cl", "beta", a_rows, "Cl [-]", "Static Cl vs beta (subspace means)")
    figs["fig08_Clp_vs_alpha"] = _fig8(model, parts)
    figs["fig09_Cn_vs_beta"] = _static_vs(model, parts, "Cn", "beta", a_rows, "Cn [-]", "Static Cn vs beta (subspace means)")
    figs["fig10_validation_stall"] = _fig10(result)
    return figs


def diagnosis_figures(diagnosis, top: int = 3) -> dict:
    """Per finding (the claimed ones, else the ``top`` best): the held-out residual of each affected channel
    before and after the augmentation over time, with the located windows of that maneuver shaded."""
    figs = {}
    chosen = [f for f in diagnosis.findings if f.claimed] or list(diagnosis.findings[:top])
    for f in chosen:
        chans = list(f.series)[:3]
        if not chans:
            continue
        fig, axes = plt.subplots(len(chans), 1, figsize=(6.4, 2.2 * len(chans) + 0.8), sharex=True, squeeze=False)
        for ax, ch in zip(axes[:, 0], chans):
            man, t0, y0, t1, y1 = f.series[ch]
            ax.plot(t0, y0, lw=0.7, label="baseline")
            ax.plot(t1, y1, lw=0.7, label=f"with {f.effect}")
            for e in diagnosis.located:
                for m, a, b in e.windows:
                    if m == man and ch in e.channels:
                        ax.axvspan(a, b, color="0.85", zorder=0)
            for a, b in f.fit.setup.get("schedule", {}).get(man, ()):  # a step input's inferred deployments
                ax.axvspan(a, b, color="tab:orange", alpha=0.15, zorder=0)
            unit = "-" if f.layer == "modeling" else "SI"
            what = "equation error" if f.layer == "modeling" else "innovation"
            ax.set_ylabel(f"{ch} {what} [{unit}]", fontsize=8)
            ax.grid(alpha=0.3)
        _legend(axes[0, 0], fontsize=7)
        shaded = "located windows" + (", orange: inferred deployed" if f.fit.setup.get("schedule") else "")
        axes[0, 0].set_title(f"{f.effect} ({'claimed' if f.claimed else 'not claimed'}): held-out {man}; "
                             f"shaded: {shaded}", fontsize=9)
        axes[-1, 0].set_xlabel("t [s]")
        fig.tight_layout()
        figs[f"diagnosis-{f.effect}"] = fig
        if f.loops:
            figs[f"diagnosis-{f.effect}-loops"] = _loops_figure(f)
    return figs


def _loops_figure(f):
    """Hysteresis loops of a finding: the recorded coefficient against alpha, with the baseline's and the
    augmented model's."""
    chans = list(f.loops)[:3]
    fig, axes = plt.subplots(1, len(chans), figsize=(3.4 * len(chans), 3.2), squeeze=False)
    for ax, ch in zip(axes[0], chans):
        man, alpha, rec, before, after = f.loops[ch]
        deg = np.degrees(alpha)
        ax.plot(deg, rec, lw=0.8, color="k", label="recorded (smoothed)")
        ax.plot(deg, before, lw=0.8, ls="--", label="baseline")
        ax.plot(deg, after, lw=0.8, label=f"with {f.effect}")
        ax.set_xlabel("alpha [deg]")
        ax.set_ylabel(f"{ch} [-]")
        ax.grid(alpha=0.3)
    _legend(axes[0, 0], fontsize=7)
    fig.suptitle(f"{f.effect}: hysteresis loops, held-out {f.loops[chans[0]][0]}", fontsize=9)
    fig.tight_layout()
    return fig


def png_bytes(figures, dpi: int = 150) -> dict[str, bytes]:
    """{stem: PNG bytes} of matplotlib figures (each closed after)."""
    import io

    out = {}
    for stem, fig in figures.items():
        buf = io.BytesIO()
        fig.savefig(buf, format="png", dpi=dpi)
        plt.close(fig)
        out[stem] = buf.getvalue()
    return out


def subspace_figure(model, subspace: str, points: int = 121):
    """The static coefficients of one subspace and its neighbours: CL, CD and Cm of ``model`` at zero rates and
    controls over alpha, at the subspace's centre |beta|, the subspace's alpha band shaded.  Built on a bare
    :class:`matplotlib.figure.Figure` (no pyplot state), so a web server may draw it in any thread."""
    from matplotlib.figure import Figure

    g = model.grid
    where = [(i, j) for i in range(g.shape[0]) for j in range(g.shape[1]) if g.subspace_id(i, j) == subspace]
    if not where:
        raise ValueError(f"no subspace {subspace!r} in the model's grid")
    i, j = where[0]
    a_lo, a_hi = g.alpha_edges[j], g.alpha_edges[j + 1]
    b_mid = 0.5 * (g.beta_edges[i] + g.beta_edges[i + 1])
    width = a_hi - a_lo
    alpha = np.linspace(max(g.alpha_edges[0], a_lo - width), min(g.alpha_edges[-1], a_hi + width), points)
    pts = {"alpha": alpha, "beta": np.full_like(alpha, b_mid)}
    for v in model.variables:
        if v not in pts:
            pts[v] = np.zeros_like(alpha)
    C = model.evaluate(pts)
    fig = Figure(figsize=(6.4, 5.6))
    axes = fig.subplots(3, 1, sharex=True)
    for ax, coef in zip(axes, ("CL", "CD", "Cm")):
        ax.axvspan(np.degrees(a_lo), np.degrees(a_hi), color="#d8e6f3", label=f"subspace {subspace}")
        ax.plot(np.degrees(alpha), C[coef], color="#1f4e79")
        ax.set_ylabel(f"{coef} [-]")
        ax.grid(True, alpha=0.3)
    _legend(axes[0], loc="best", fontsize=8)
    axes[0].set_title(f"Static coefficients through {subspace} (|beta| {np.degrees(b_mid):.1f} deg, rates and "
                      "controls zero)", fontsize=9)
    axes[-1].set_xlabel("alpha [deg]")
    fig.tight_layout()
    return fig
