"""Plots (PNG), results.json and report.md of a validation run."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from dlsm_plugin.io.files import atomic_path, write_json
from dlsm_plugin.material import PAPER_ROCK


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path: Path):
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110, bbox_inches="tight", format="png")
    _plt().close(fig)


def plot_all(results: dict, out: Path) -> list[str]:
    plt = _plt()
    st = results["studies"]
    files = []
    if "intact_lr" in st:
        rows = st["intact_lr"]["rows"]
        lr = np.array([r["lr"] for r in rows])
        fig, ax = plt.subplots(figsize=(5, 3.6))
        ax.loglog(1 / lr, [100 * r["l2_error_mean"] for r in rows], "o-", label="relative L2 (mean of 7 probes)")
        ax.loglog(1 / lr, [100 * r["peak_error_mean"] for r in rows], "s--", label="peak error (mean)")
        ax.set_xlabel("wavelength / d  (= 1/lr)")
        ax.set_ylabel("error (%)")
        ax.set_title("Fig 5: intact column, half-sine vs exact")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend()
        _save(fig, out / "fig5_error_vs_lr.png")
        files.append("fig5_error_vs_lr.png")
    if "single_joint" in st:
        fig, ax = plt.subplots(figsize=(5.5, 3.8))
        Kn = np.logspace(np.log10(0.02), np.log10(20), 200)
        ax.semilogx(Kn, 2 * Kn / np.sqrt(1 + 4 * Kn**2), "k:", label="harmonic |T1| (closed form)")
        for label, mk in (("fine", "o"), ("coarse", "x")):
            rows = st["single_joint"].get(label, [])
            if not rows:
                continue
            k = [r["Kn"] for r in rows]
            if label == "fine":
                ax.semilogx(k, [r["T_vws"] for r in rows], "k-", lw=1, label="VWS (peak ratio)")
            ax.semilogx(k, [r["T_dlsm"] for r in rows], mk, label=f"DLSM lr=1/{round(1 / rows[0]['lr'])}")
        ax.set_xlabel("Kn = kn / (omega Z)")
        ax.set_ylabel("|T1|")
        ax.set_title("Fig 7: transmission across one joint")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
        _save(fig, out / "fig7_T1_vs_Kn.png")
        files.append("fig7_T1_vs_Kn.png")
    if "rotation" in st:
        rows = st["rotation"]["rows"]
        fig, ax = plt.subplots(figsize=(5, 3.4))
        rot = [r["rotation_deg"] for r in rows]
        ax.plot(rot, [r["T_dlsm"] for r in rows], "o-", label="DLSM (this code)")
        ax.axhline(rows[0]["T_vws"], color="k", lw=1, label="VWS")
        paper = st["rotation"]["paper"]
        ax.plot([0, 15, 30, 45], [paper[k] for k in ("0", "15", "30", "45")], "s--", label="paper's DLSM")
        ax.set_xlabel("lattice rotation (deg)")
        ax.set_ylabel("|T1|, kn = 400 GPa/m")
        ax.set_title("Table 1: lattice rotation")
        ax.legend(fontsize=8)
        ax.grid(alpha=0.3)
        _save(fig, out / "table1_rotation.png")
        files.append("table1_rotation.png")
    if "joint_set" in st:
        rows = st["joint_set"]["rows"]
        fig, ax = plt.subplots(figsize=(5.5, 3.8))
        for N in sorted({r["N"] for r in rows}):
            rr = [r for r in rows if r["N"] == N]
            (line,) = ax.plot([r["xi"] for r in rr], [r["T_vws"] for r in rr], "-", lw=1)
            ax.plot([r["xi"] for r in rr], [r["T_dlsm"] for r in rr], "o", color=line.get_color(), label=f"N={N}")
        ax.set_xlabel("xi = spacing / wavelength")
        ax.set_ylabel("|TN|, kn = 1000 GPa/m")
        ax.set_title("Fig 9: joint sets (lines VWS, dots DLSM)")
        ax.legend(fontsize=8)
        ax.grid(alpha=0.3)
        _save(fig, out / "fig9_TN_vs_xi.png")
        files.append("fig9_TN_vs_xi.png")
    if "waveforms" in st:
        for key, title in (
            ("fig8", "Fig 8: one joint, kn = 2000 GPa/m"),
            ("fig10", "Fig 10: 8 joints, xi = 0.2, kn = 2000 GPa/m"),
        ):
            w = st["waveforms"].get(key)
            if not w:
                continue
            s = w["series"]
            fig, ax = plt.subplots(figsize=(6, 3.4))
            ax.plot(1e6 * np.asarray(s["time"]), s["vws"], "k-", lw=1.5, label="VWS")
            ax.plot(
                1e6 * np.asarray(s["time"]), s["dlsm"], "r--", lw=1.2, label=f"DLSM (L2 {100 * w['waveform_l2']:.2f} %)"
            )
            ax.set_xlabel("time (us)")
            ax.set_ylabel("transmitted velocity (m/s)")
            ax.set_title(title)
            ax.legend(fontsize=8)
            ax.grid(alpha=0.3)
            _save(fig, out / f"{key}_waveform.png")
            files.append(f"{key}_waveform.png")
    if "barton_bandis" in st:
        files += _plot_barton_bandis(plt, st["barton_bandis"], out)
    if "coulomb" in st:
        files += _plot_coulomb(plt, st["coulomb"], out)
    if "oblique" in st:
        files += _plot_oblique(plt, st["oblique"], out)
    if "rotated_shares" in st:
        files += _plot_rotated_shares(plt, st["rotated_shares"], out)
    return files


def _plot_barton_bandis(plt, bb: dict, out: Path) -> list[str]:
    """|T1| against the amplitude (reference curve, model dots, the linear joint), and the waveforms."""
    fig, ax = plt.subplots(figsize=(5.5, 3.8))
    c = bb["curve"]
    ax.semilogx(c["amplitude"], c["T_ref"], "k-", lw=1, label="reference (nonlinear_p)")
    rows = bb["rows"]
    ax.semilogx([r["amplitude"] for r in rows], [r["T_dlsm"] for r in rows], "o", label="DLSM, 1 joint")
    s = bb["joint_set"]
    ax.semilogx([s["amplitude"]], [s["T_ref"]], "ks", mfc="none", label=f"reference, {s['N']} joints")
    ax.semilogx([s["amplitude"]], [s["T_dlsm"]], "x", ms=8, label=f"DLSM, {s['N']} joints (xi = {s['xi']:g})")
    ax.axhline(bb["T_linear"], color="grey", ls=":", label="linear joint of kn (VWS)")
    ax.set_xlabel("incident particle velocity (m/s)")
    ax.set_ylabel("|T| (peak ratio)")
    ax.set_title(
        f"Barton-Bandis joint, kn = {rows[0]['kn_Pa_per_m'] / 1e9:.0f} GPa/m, Vm = {rows[0]['max_closure']:g} m"
    )
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7)
    _save(fig, out / "barton_bandis_T_vs_amplitude.png")
    fig, ax = plt.subplots(figsize=(6, 3.4))
    for key, ser in bb["series"].items():
        amp = float(key[1:]) if key.startswith("a") else s["amplitude"]
        label = f"{key[1:]} m/s" if key.startswith("a") else f"{s['N']} joints, {amp:g} m/s"
        (line,) = ax.plot(1e6 * np.asarray(ser["time"]), np.asarray(ser["ref"]) / amp, "-", lw=1.4, label=label)
        ax.plot(1e6 * np.asarray(ser["time"]), np.asarray(ser["dlsm"]) / amp, "--", color="k", lw=0.8)
    ax.set_xlabel("time (us)")
    ax.set_ylabel("transmitted / incident amplitude")
    ax.set_title("Barton-Bandis: transmitted pulses (lines reference, dashed DLSM)")
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
    _save(fig, out / "barton_bandis_waveforms.png")
    return ["barton_bandis_T_vs_amplitude.png", "barton_bandis_waveforms.png"]


def _plot_coulomb(plt, cs: dict, out: Path) -> list[str]:
    """Slip histories and transmitted S pulses, model against the reference."""
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(10, 3.6))
    for r in cs["rows"]:
        ser = cs["series"][f"sn{r['normal_stress']:g}"]
        t = 1e6 * np.asarray(ser["time"])
        tag = f"sigma_n = {r['normal_stress'] / 1e6:g} MPa"
        (line,) = a1.plot(t, 1e6 * np.asarray(ser["slip_ref"]), "-", lw=1.4, label=f"reference, {tag}")
        a1.plot(t, 1e6 * np.asarray(ser["slip"]), "--", color="k", lw=0.9)
        a2.plot(t, ser["ref"], "-", color=line.get_color(), lw=1.4, label=tag)
        a2.plot(t, ser["dlsm"], "--", color="k", lw=0.9)
    a1.set_xlabel("time (us)")
    a1.set_ylabel("slip (um)")
    a1.set_title("Coulomb joint: slip (dashed DLSM)")
    a2.set_xlabel("time (us)")
    a2.set_ylabel("transmitted velocity (m/s)")
    a2.set_title("transmitted S pulse (dashed DLSM)")
    for a in (a1, a2):
        a.legend(fontsize=7)
        a.grid(alpha=0.3)
    _save(fig, out / "coulomb_slip.png")
    return ["coulomb_slip.png"]


def _plot_oblique(plt, ob: dict, out: Path) -> list[str]:
    """T against the angle of incidence (Schoenberg's curve, DLSM points) and the waveforms."""
    c = ob["curve"]
    rows = [r for r in ob["rows"] if r["lr"] == ob["lr"]]
    fig, ax = plt.subplots(figsize=(5.5, 3.8))
    ax.plot(c["theta_deg"], c["T_P"], "k-", lw=1, label="transmitted P (Schoenberg)")
    ax.plot(c["theta_deg"], c["T_S"], "k--", lw=1, label="transmitted SV (Schoenberg)")
    for key, mk, lab in (("P_ratio", "o", "DLSM P"), ("S_ratio", "s", "DLSM SV")):
        ax.plot([r["theta_deg"] for r in rows], [r[key] for r in rows], mk, mfc="none", label=lab)
    ax.set_xlabel("angle of incidence (deg)")
    ax.set_ylabel("peak ratio (signed)")
    kn, ks = ob["kn_Pa_per_m"] / 1e9, ob["ks_Pa_per_m"] / 1e9
    ax.set_title(f"Oblique P on one joint, kn = {kn:g}, ks = {ks:g} GPa/m, lr = 1/{round(1 / ob['lr'])}")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    _save(fig, out / "oblique_T_vs_angle.png")
    series = ob.get("series", {})
    if not series:
        return ["oblique_T_vs_angle.png"]
    fig, axs = plt.subplots(len(series), 2, figsize=(10, 2.6 * len(series)), squeeze=False)
    for (theta, s), (axp, axs_) in zip(series.items(), axs):
        for ax, tau, a, ref, wave in ((axp, "tau_P", "a_P", "ref_P", "P"), (axs_, "tau_S", "a_S", "ref_S", "SV")):
            ax.plot(1e6 * np.asarray(s[tau]), s[ref], "k-", lw=1.5, label="Schoenberg")
            ax.plot(1e6 * np.asarray(s[tau]), s[a], "r--", lw=1.2, label="DLSM")
            ax.set_title(f"{theta} deg: transmitted {wave}", fontsize=9)
            ax.grid(alpha=0.3)
            if not np.any(s[ref]):  # no converted SV at normal incidence: show it on the P scale
                ax.set_ylim(-0.1, 0.1)
        axp.set_ylabel("velocity (m/s)")
        axp.legend(fontsize=7)
    for ax in axs[-1]:
        ax.set_xlabel("time after the wave's arrival, tau (us)")
    fig.tight_layout()
    _save(fig, out / "oblique_waveforms.png")
    return ["oblique_T_vs_angle.png", "oblique_waveforms.png"]


def _rotated_groups(rs: dict) -> dict:
    """{(column, width in d, shares): rows by rotation} of the rotated_shares study."""
    groups: dict = {}
    for r in rs["rows"]:
        width = 0 if r["column"] == "periodic" else round(r["width_d"])
        groups.setdefault((r["column"], width, r["shares"]), []).append(r)
    return groups


def _plot_rotated_shares(plt, rs: dict, out: Path) -> list[str]:
    """The joint's error (against the intact column through the exact joint) against the lattice rotation."""
    fig, ax = plt.subplots(figsize=(5.8, 3.8))
    for (column, width, shares), rows in _rotated_groups(rs).items():
        label = f"{column}{'' if column == 'periodic' else f' {width} d'}, {shares}"
        style = "-o" if shares == "balanced" else ":s"
        ax.plot(
            [r["rotation_deg"] for r in rows], [100 * r["joint_error"] for r in rows], style, mfc="none", label=label
        )
    for bar, ls in ((0.1, "--"), (0.5, "-.")):
        for sgn in (-1, 1):
            ax.axhline(sgn * bar, color="k", lw=0.8, ls=ls)
    ax.set_xlabel("lattice rotation (deg)")
    ax.set_ylabel("|T1| error of the joint (%)")
    ax.set_title(f"Rotated lattices, kn = {rs['kn_Pa_per_m'] / 1e9:g} GPa/m, lr = 1/{round(1 / rs['lr'])}")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    _save(fig, out / "rotated_shares.png")
    return ["rotated_shares.png"]


def _pct(x) -> str:
    return f"{100 * x:+.3f} %"


def criteria(results: dict) -> list[tuple[str, bool, str]]:
    """The issues' acceptance figures: (criterion, passed, measured)."""
    st = results["studies"]
    out = []
    quick = results["config"].get("quick", False)
    tag = " (quick: coarser lr)" if quick else ""
    if "single_joint" in st:
        fine = st["single_joint"]["fine"]
        worst = max(abs(r["T_error"]) for r in fine)
        out.append(
            (
                f"|T1| within 0.5 % of VWS over Kn {min(r['Kn'] for r in fine)}..{max(r['Kn'] for r in fine)}{tag}",
                worst < 5e-3,
                f"worst {100 * worst:.3f} %",
            )
        )
        coarse = st["single_joint"].get("coarse", [])
        if coarse:
            worst = max(abs(r["T_error"]) for r in coarse)
            out.append(
                (
                    f"|T1| at lr=1/{round(1 / coarse[0]['lr'])} within 1.5 % of VWS",
                    worst < 1.5e-2,
                    f"worst {100 * worst:.3f} %, {np.mean([r['wall_s'] for r in coarse]):.2f} s per run",
                )
            )
    if "rotation" in st:
        rows = st["rotation"]["rows"]
        worst = max(abs(r["T_error"]) for r in rows)
        out.append((f"Table 1: every rotation within 1 % of VWS{tag}", worst < 1e-2, f"worst {100 * worst:.3f} %"))
        out.append(
            (
                "Table 1: spread over the angles under 0.5 %",
                st["rotation"]["spread"] < 5e-3,
                f"{100 * st['rotation']['spread']:.3f} %",
            )
        )
    if "joint_set" in st:
        worst = max(abs(r["T_error"]) for r in st["joint_set"]["rows"])
        out.append((f"|TN| within 1 % of VWS{tag}", worst < 1e-2, f"worst {100 * worst:.3f} %"))
    if "waveforms" in st:
        for key in ("fig8", "fig10"):
            w = st["waveforms"][key]
            out.append(
                (f"{key} waveform relative L2 under 3 %", w["waveform_l2"] < 3e-2, f"{100 * w['waveform_l2']:.3f} %")
            )
    if "barton_bandis" in st:
        bb = st["barton_bandis"]
        rows = bb["rows"]
        worst = max(abs(r["T_error"]) for r in rows)
        out.append(
            (
                f"Barton-Bandis: |T1| within 0.5 % of the reference at {len(rows)} amplitudes, "
                "|T1| changing by >= 20 % over them",
                worst < 5e-3 and bb["T_change"] >= 0.2 and len(rows) >= 3,
                f"worst {100 * worst:.3f} %, |T1| changes by {100 * bb['T_change']:.1f} %",
            )
        )
        s = bb["joint_set"]
        out.append(
            (
                f"Barton-Bandis: N = {s['N']} joints within 1 % of the reference",
                abs(s["T_error"]) < 1e-2,
                f"{100 * s['T_error']:+.3f} %",
            )
        )
    if "coulomb" in st:
        rows = st["coulomb"]["rows"]
        worst_t = max(abs(r["T_error"]) for r in rows)
        worst_s = max(abs(r["slip_error"]) for r in rows)
        kinds = sorted({"slips" if r["slips"] else "sticks" for r in rows})
        out.append(
            (
                f"Coulomb S: transmitted peak and slip within 1 % of the reference ({', '.join(kinds)})",
                worst_t < 1e-2 and worst_s < 1e-2 and len(kinds) == 2,
                f"peak worst {100 * worst_t:.3f} %, slip worst {100 * worst_s:.3f} %",
            )
        )
    if "oblique" in st:
        ob = st["oblique"]
        rows = [r for r in ob["rows"] if r["lr"] == ob["lr"]]
        angles = "/".join(f"{a:g}" for a in sorted({r["theta_deg"] for r in rows}))
        runs = {r["theta_deg"]: r["total_wall_s"] for r in rows}  # one run per angle, its lines share it
        wall = sum(runs.values()) / len(runs)
        for wave, what in (("P", "transmitted P"), ("S", "converted SV")):
            worst = max(rows, key=lambda r: abs(r[f"{wave}_error"]))
            out.append(
                (
                    f"Oblique P, {what} peak within 1 % of Schoenberg at {angles} deg, lr = 1/{round(1 / ob['lr'])}",
                    abs(worst[f"{wave}_error"]) < 1e-2,
                    f"worst {_pct(worst[f'{wave}_error'])} ({worst['theta_deg']:g} deg, {worst['line_d']} d behind); "
                    f"{wall:.1f} s per angle",
                )
            )
    if "rotated_shares" in st:
        rs = st["rotated_shares"]
        lr = f"lr = 1/{round(1 / rs['lr'])}"
        for (column, width, shares), rows in _rotated_groups(rs).items():
            if shares != "balanced":
                continue
            bar = 1e-3 if column == "periodic" else 5e-3
            worst = max(rows, key=lambda r: abs(r["joint_error"]))
            where = "periodic columns" if column == "periodic" else f"roller sides {width} d apart"
            angles = "/".join(f"{r['rotation_deg']:g}" for r in rows)
            out.append(
                (
                    f"Rotated lattices ({angles} deg), {where}, per-particle shares: |T1| of the joint within "
                    f"{100 * bar:g} % at {lr}",
                    abs(worst["joint_error"]) < bar,
                    f"worst {_pct(worst['joint_error'])} ({worst['rotation_deg']:g} deg; against VWS "
                    f"{_pct(worst['T_error'])})",
                )
            )
    return out


def write_report(results: dict, out: Path) -> Path:
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    files = plot_all(results, out)
    # results.json without the waveform series (those go to waveforms.npz)
    series = {}
    slim = {"config": results["config"], "wall_s": results["wall_s"], "studies": {}}
    for name, study in results["studies"].items():
        if name == "waveforms":
            slim["studies"][name] = {k: {kk: vv for kk, vv in v.items() if kk != "series"} for k, v in study.items()}
            for k, v in study.items():
                for kk, arr in v["series"].items():
                    series[f"{k}_{kk}"] = np.asarray(arr)
        elif "series" in study:  # the joint laws with state: their histories go to waveforms.npz too
            slim["studies"][name] = {k: v for k, v in study.items() if k != "series"}
            for k, v in study["series"].items():
                for kk, arr in v.items():
                    series[f"{name}_{k}_{kk}"] = np.asarray(arr)
        else:
            slim["studies"][name] = study
    crit = criteria(results)
    slim["criteria"] = [{"criterion": c, "passed": p, "measured": m} for c, p, m in crit]
    write_json(out / "results.json", slim)
    if series:
        with atomic_path(out / "waveforms.npz") as tmp:
            with open(tmp, "wb") as fh:
                # numpy's stub lets a ** dict fill savez's allow_pickle: bool; the keys are "<study>_<series>"
                np.savez(fh, **series)  # type: ignore[arg-type]
    lines = [
        "# DLSM validation report",
        "",
        f"Paper's rock: rho = {PAPER_ROCK.rho} kg/m^3, E = {PAPER_ROCK.E / 1e9:.3f} GPa, nu = {PAPER_ROCK.nu}, "
        f"Cp = {PAPER_ROCK.Cp:.2f} m/s, Z = {PAPER_ROCK.Z:.4e} kg/(m^2 s). "
        f"Mode: {'quick' if results['config'].get('quick') else 'full'}. "
        f"Wall time: {sum(results['wall_s'].values()):.0f} s.",
        "",
        "## Acceptance figures",
        "",
        "| criterion | measured | pass |",
        "|---|---|---|",
    ]
    lines += [f"| {c} | {m} | {'yes' if p else '**NO**'} |" for c, p, m in crit]
    st = results["studies"]
    if "intact_lr" in st:
        lines += [
            "",
            "## Fig 5: intact column, error against lr",
            "",
            "![](fig5_error_vs_lr.png)",
            "",
            "| lr | f (Hz) | L2 mean | L2 max | peak mean | peak max | particles | steps | wall (s) |",
            "|---|---|---|---|---|---|---|---|---|",
        ]
        lines += [
            f"| {r['d_over_lambda']} | {r['frequency_Hz']:.4g} | {100 * r['l2_error_mean']:.3f} % | "
            f"{100 * r['l2_error_max']:.3f} % | {100 * r['peak_error_mean']:.3f} % | {100 * r['peak_error_max']:.3f} % | "
            f"{r['n_particles']} | {r['n_steps']} | {r['wall_s']:.2f} |"
            for r in st["intact_lr"]["rows"]
        ]
    if "single_joint" in st:
        lines += ["", "## Fig 7: |T1| against Kn", "", "![](fig7_T1_vs_Kn.png)", ""]
        for rows in st["single_joint"].values():
            if not rows:
                continue
            lines += [
                f"lr = 1/{round(1 / rows[0]['lr'])}:",
                "",
                "| Kn | kn (GPa/m) | DLSM | VWS | error | harmonic |T1| | wall (s) |",
                "|---|---|---|---|---|---|---|",
            ]
            lines += [
                f"| {r['Kn']:g} | {r['kn_Pa_per_m'] / 1e9:.1f} | {r['T_dlsm']:.5f} | {r['T_vws']:.5f} | {_pct(r['T_error'])} | "
                f"{r['T1_harmonic']:.5f} | {r['wall_s']:.2f} |"
                for r in rows
            ]
            lines.append("")
    if "rotation" in st:
        paper = st["rotation"]["paper"]
        lines += [
            "## Table 1: lattice rotation (kn = 400 GPa/m)",
            "",
            "![](table1_rotation.png)",
            "",
            "| rotation | DLSM | VWS | error | paper's DLSM | paper's error vs VWS |",
            "|---|---|---|---|---|---|",
        ]
        for r in st["rotation"]["rows"]:
            p = paper.get(str(int(r["rotation_deg"])))
            pe = _pct(p / r["T_vws"] - 1) if p else ""
            lines.append(
                f"| {r['rotation_deg']:g} deg ({r['rotation_exact_deg']:.3f}, period {r['width'] / r['d']:.2f} d) | {r['T_dlsm']:.5f} | {r['T_vws']:.5f} | {_pct(r['T_error'])} | {p or ''} | {pe} |"
            )
        lines += ["", f"Spread over the angles: {100 * st['rotation']['spread']:.3f} %.", ""]
    if "joint_set" in st:
        lines += [
            "## Fig 9: |TN| against xi (kn = 1000 GPa/m)",
            "",
            "![](fig9_TN_vs_xi.png)",
            "",
            "| N | xi | DLSM | VWS | error | particles | wall (s) |",
            "|---|---|---|---|---|---|---|",
        ]
        lines += [
            f"| {r['N']} | {r['xi']:g} | {r['T_dlsm']:.5f} | {r['T_vws']:.5f} | {_pct(r['T_error'])} | {r['n_particles']} | {r['wall_s']:.2f} |"
            for r in st["joint_set"]["rows"]
        ]
        lines.append("")
    if "waveforms" in st:
        lines += ["## Figs 8 and 10: transmitted waveforms (kn = 2000 GPa/m)", ""]
        for key in ("fig8", "fig10"):
            w = st["waveforms"][key]
            lines += [
                f"![]({key}_waveform.png)",
                "",
                f"{key}: N = {w['N']}, |T| DLSM {w['T_dlsm']:.5f} vs VWS {w['T_vws']:.5f} ({_pct(w['T_error'])}), "
                f"waveform relative L2 {100 * w['waveform_l2']:.3f} %.",
                "",
            ]
    lines += _joint_law_sections(st, results["wall_s"])
    if "oblique" in st:
        lines += _oblique_section(st["oblique"], results["wall_s"].get("oblique"))
    if "rotated_shares" in st:
        lines += _rotated_section(st["rotated_shares"], results["wall_s"].get("rotated_shares"))
    lines += ["Files: " + ", ".join(files + ["results.json"]), ""]
    with atomic_path(out / "report.md") as tmp:
        tmp.write_text("\n".join(lines))
    return out / "report.md"


def _joint_law_sections(st: dict, wall: dict) -> list[str]:
    """The report's sections of the joint laws with state (each case: model, reference, error, runtime)."""
    lines: list[str] = []
    if "barton_bandis" in st:
        bb = st["barton_bandis"]
        r0 = bb["rows"][0]
        lines += [
            "",
            "## Barton-Bandis joints: |T| against the incident amplitude",
            "",
            f"Initial stiffness kn = {r0['kn_Pa_per_m'] / 1e9:.1f} GPa/m (Kn = kn/(omega Z) of the linear "
            f"joint: |T1| = {bb['T_linear']:.5f}), max_closure = {r0['max_closure']:g} m, lr = d / wavelength "
            f"= 1/{round(1 / r0['lr'])}; reference: analytic.nonlinear_p "
            f"(the method of characteristics). Study wall time {wall.get('barton_bandis', 0.0):.1f} s.",
            "",
            "![](barton_bandis_T_vs_amplitude.png)",
            "",
            "![](barton_bandis_waveforms.png)",
            "",
            "| N | amplitude (m/s) | DLSM | reference | error | max closure / Vm (DLSM, ref) | waveform L2 | particles | run (s) | reference (s) |",
            "|---|---|---|---|---|---|---|---|---|---|",
        ]
        for r in bb["rows"] + [bb["joint_set"]]:
            lines.append(
                f"| {r['N']} | {r['amplitude']:g} | {r['T_dlsm']:.5f} | {r['T_ref']:.5f} | {_pct(r['T_error'])} | "
                f"{r['closure_max_dlsm'] / r['max_closure']:.4f}, {r['closure_max_ref'] / r['max_closure']:.4f} | "
                f"{100 * r['waveform_l2']:.3f} % | {r['n_particles']} | {r['total_wall_s']:.2f} | {r['reference_s']:.2f} |"
            )
        lines += ["", f"|T1| changes by {100 * bb['T_change']:.1f} % over the amplitudes.", ""]
    if "coulomb" in st:
        rows = st["coulomb"]["rows"]
        r0 = rows[0]
        lines += [
            "## Coulomb joint: normally incident S wave under an initial normal stress",
            "",
            f"ks = {r0['ks_Pa_per_m'] / 1e9:.1f} GPa/m, incident {r0['amplitude']:g} m/s "
            f"(shear stress {r0['amplitude'] * PAPER_ROCK.Zs / 1e6:.2f} MPa), lr = d / S wavelength = "
            f"1/{round(1 / r0['lr'])}, the normal stress from [initial_stress]; reference: analytic.coulomb_s. "
            f"Study wall time {wall.get('coulomb', 0.0):.1f} s.",
            "",
            "![](coulomb_slip.png)",
            "",
            "| sigma_n (MPa) | strength (MPa) | DLSM T | reference T | error | slip DLSM (um) | reference (um) | error | sigma_n drift | run (s) |",
            "|---|---|---|---|---|---|---|---|---|---|",
        ]
        for r in rows:
            lines.append(
                f"| {r['normal_stress'] / 1e6:g} | {r['strength'] / 1e6:.3f} | {r['T_dlsm']:.5f} | {r['T_ref']:.5f} | "
                f"{_pct(r['T_error'])} | {1e6 * r['slip_dlsm']:.4f} | {1e6 * r['slip_ref']:.4f} | "
                f"{_pct(r['slip_error'])} | {r['normal_stress_drift']:.1e} | {r['total_wall_s']:.2f} |"
            )
        lines.append("")
    return lines


def _oblique_section(ob: dict, wall) -> list[str]:
    kn, ks = ob["kn_Pa_per_m"] / 1e9, ob["ks_Pa_per_m"] / 1e9
    lines = [
        f"## Oblique incidence: a P wave on one joint (kn = {kn:g}, ks = {ks:g} GPa/m)",
        "",
        "![](oblique_T_vs_angle.png)",
        "",
        "![](oblique_waveforms.png)",
        "",
        "A slab one lattice plane thick along the joint's strike (periodic), roller sides, the joint "
        "tilted by the angle of incidence (the lattice aligned with the box); each line is 41 probes "
        "parallel to the joint at the given distance behind it, their waveforms averaged on the "
        "delay-aligned time. Error: the line's peak against Schoenberg's driven by the lattice's own "
        "incident pulse (criterion); ratio error: peak over the incident peak against the exact "
        "pulse's peak ratio (as the column studies count). At 0 deg the S column is the S peak over "
        "the incident's.",
        "",
        "| angle | lr | line | P DLSM | P ref | P error | P ratio error | S DLSM | S ref | S error | "
        "S ratio error | S single spread | L2 P / S | S lag (us) | box (m) | particles | steps | wall (s) |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in ob["rows"]:
        lag = "" if r["theta_deg"] == 0 else f"{1e6 * r['S_lag_s']:.2f}"
        l2s = "" if r["theta_deg"] == 0 else f" / {100 * r['S_l2']:.2f} %"
        lines.append(
            f"| {r['theta_deg']:g} deg | 1/{round(1 / r['lr'])} | {r['line_d']} d | {r['P_dlsm']:.5f} | "
            f"{r['P_ref']:.5f} | {_pct(r['P_error'])} | {_pct(r['P_ratio_error'])} | {r['S_dlsm']:.5f} | "
            f"{r['S_ref']:.5f} | {_pct(r['S_error'])} | {_pct(r['S_ratio_error'])} | "
            f"{100 * r['S_single_spread']:.2f} % | {100 * r['P_l2']:.2f} %{l2s} | {lag} | "
            f"{r['width_m']:.3f} x {r['height_m']:.3f} | {r['n_particles']} | {r['n_steps']} | {r['total_wall_s']:.1f} |"
        )
    if wall is not None:
        lines += ["", f"Section wall time {wall:.0f} s (every run, the references and the curve)."]
    return lines + [""]


def _rotated_section(rs: dict, wall) -> list[str]:
    lines = [
        f"## Rotated lattices: per-particle joint shares (kn = {rs['kn_Pa_per_m'] / 1e9:g} GPa/m, "
        f"lr = 1/{round(1 / rs['lr'])})",
        "",
        "![](rotated_shares.png)",
        "",
        "The Table 1 column on a lattice rotated about z, periodic (one lattice period wide) or between "
        'roller faces, with the per-particle shares (`[solver] joint_shares = "balanced"`) and the '
        'provisional ones ("area"). *vs VWS*: the peak ratio against VWS as in Table 1, the lattice\'s '
        "dispersion over the column included. *Joint error* (criterion): the transmitted peak against "
        "the same column run without the joint, its transmitted record passed through the exact joint, "
        "so that only the joint's own error is left; L2 the waveform's against it.",
        "",
        "| rotation | column | shares | T DLSM | T VWS | vs VWS | joint error | joint L2 | cut bonds solved / kept "
        "| particles | steps | wall (s) |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rs["rows"]:
        col = "periodic" if r["column"] == "periodic" else f"roller {r['width_d']:g} d"
        solved = "" if r["shares_solved"] is None else f"{r['shares_solved']} / {r['shares_kept']}"
        lines.append(
            f"| {r['rotation_exact_deg']:.3f} deg | {col} | {r['shares']} | {r['T_dlsm']:.5f} | {r['T_vws']:.5f} | "
            f"{_pct(r['T_error'])} | {_pct(r['joint_error'])} | {100 * r['joint_l2']:.2f} % | {solved} | "
            f"{r['n_particles']} | {r['n_steps']} | {r['total_wall_s']:.1f} |"
        )
    if wall is not None:
        lines += ["", f"Section wall time {wall:.0f} s (every run and its intact twin)."]
    return lines + [""]


__all__ = ["criteria", "plot_all", "write_report"]
