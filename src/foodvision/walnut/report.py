"""Tables, figures and the HTML report of an evaluation (section 5.5).

:func:`table_rows` turns :func:`foodvision.walnut.protocol.evaluate`'s result
into the rows of tables 5.3, 5.4 and 5.5 (percent, with the dissertation's
numbers beside ours); :func:`curve_figure` draws fig. 5.8,
:func:`recall_figure` the shell-recall against meat-loss curve,
:func:`montage_figure` a fig. 5.1(b)-like sample of images; :func:`write_report`
puts them all in one HTML page with ``results.json`` next to it.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from foodvision.io.atomic import atomic_write_json
from foodvision.report.html import HtmlReport
from foodvision.walnut.protocol import REFERENCE

__all__ = ["table_rows", "curve_figure", "recall_figure", "montage_figure", "write_report", "print_tables",
           "FAMILY_TITLES"]

FAMILY_TITLES = {"lbp_var": "LBP+VAR", "gabor": "Gabor", "wavelet": "Wavelet", "cs_glcm": "CS-GLCM",
                 "histogram": "Histogram based statistics"}


def _pm(d: dict[str, float]) -> str:
    return f"{100 * d['mean']:.2f} ± {100 * d['std']:.2f}"


def _ref(t: tuple[float, float]) -> str:
    return f"{t[0]:.2f} ± {t[1]:.2f}"


def table_rows(result: dict[str, Any]) -> dict[str, tuple[list[str], list[list[Any]]]]:
    """Header and rows of tables 5.3, 5.4, 5.5, the family counts and the confusion matrices."""
    out: dict[str, tuple[list[str], list[list[Any]]]] = {}
    h = ["method", "# features", "accuracy %", "shell accuracy %", "meat accuracy %",
         "text: accuracy %", "text: shell %", "text: meat %"]
    rows = []
    for key, name in (("svm_rfe", "SVM-RFE"), ("svm_all", "SVM")):
        r, ref = result[key], REFERENCE[key]
        rows.append([name, r["n_features"], _pm(r["accuracy"]), _pm(r["shell_accuracy"]), _pm(r["meat_accuracy"]),
                     _ref(ref["accuracy"]), _ref(ref["shell_accuracy"]), _ref(ref["meat_accuracy"])])
    out["table_5_3"] = (h, rows)
    h = ["feature family", "# features", "test error %", "shell accuracy %", "meat accuracy %",
         "text: error %", "text: shell %", "text: meat %"]
    rows = []
    for fam, r in result.get("families", {}).items():
        ref = REFERENCE["families"].get(fam)
        rows.append([FAMILY_TITLES.get(fam, fam), r["n_features"], _pm(r["test_error"]), _pm(r["shell_accuracy"]),
                     _pm(r["meat_accuracy"])] + ([_ref(ref["test_error"]), _ref(ref["shell_accuracy"]),
                                                   _ref(ref["meat_accuracy"])] if ref else ["", "", ""]))
    out["table_5_4"] = (h, rows)
    h = ["feature", "family", "times in top 6", "mean rank in top 6"]
    rows = [[t["name"], FAMILY_TITLES.get(t["family"], t["family"]), t["count"], round(t["mean_rank"], 2)]
            for t in result.get("top_features", [])[:15]]
    out["table_5_5"] = (h, rows)
    n_top = result.get("config", {}).get("n_top", 6)
    h = ["family", f"feature slots in the top {n_top}", "share %"]
    tot = max(sum(result.get("top_families", {}).values()), 1)
    out["table_5_5_families"] = (h, [[FAMILY_TITLES.get(f, f), c, round(100 * c / tot, 1)]
                                     for f, c in result.get("top_families", {}).items()])
    h = ["method", "a: shell as shell", "b: meat as shell", "c: shell as meat", "d: meat as meat"]
    rows = []
    for key, name in (("svm_rfe", "SVM-RFE"), ("svm_all", "SVM (56)")):
        (a, b), (c, d) = result[key]["confusion"]
        rows.append([name, a, b, c, d])
    for fam, r in result.get("families", {}).items():
        (a, b), (c, d) = r["confusion"]
        rows.append([FAMILY_TITLES.get(fam, fam), a, b, c, d])
    out["confusion"] = (h, rows)
    return out


def curve_figure(result: dict[str, Any]):
    """Fig. 5.8: training and test accuracy against the number of SVM-RFE features.

    As in the text, only +1 std error bars are drawn for training and -1 std
    for test.
    """
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    c = result["curve"]
    k = np.array([e["k"] for e in c])
    trm, trs = np.array([e["train_mean"] for e in c]) * 100, np.array([e["train_std"] for e in c]) * 100
    tem, tes = np.array([e["test_mean"] for e in c]) * 100, np.array([e["test_std"] for e in c]) * 100
    fig, ax = plt.subplots(figsize=(7, 4.2))
    ax.errorbar(k, trm, yerr=[np.zeros_like(trs), trs], fmt="-o", ms=3, capsize=2, label="training (+1 std)")
    ax.errorbar(k, tem, yerr=[tes, np.zeros_like(tes)], fmt="-s", ms=3, capsize=2, label="test (-1 std)")
    ax.set_xlabel("number of features (SVM-RFE)")
    ax.set_ylabel("accuracy (%)")
    lo = float(np.nanmin(tem - tes))
    ax.set_ylim(max(50.0, lo - 2), 100.5)
    ax.set_xlim(0, len(k) + 1)
    ax.grid(alpha=0.3)
    ax.legend(loc="lower right")
    ax.set_title(f"mean and std over {result['n_trials']} trials")
    return fig


def recall_figure(result: dict[str, Any]):
    """Shell recall against meat loss (pooled test scores over the trials)."""
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4.2))
    for key, name in (("svm_rfe", "SVM-RFE top features"), ("svm_all", "SVM, all 56")):
        cur = result["shell_recall_curve"][key]
        loss = np.array(cur["meat_loss"]) * 100
        ax.step(loss[1:], np.array(cur["shell_recall"][1:]) * 100, where="post", label=name)
        z = cur["at_zero"]
        ax.plot([max(z["meat_loss"] * 100, 1e-2)], [z["shell_recall"] * 100], "o", color=ax.lines[-1].get_color())
    ax.set_xscale("log")
    ax.set_xlabel("meat loss (% of meat rejected)")
    ax.set_ylabel("shell recall (% of shells rejected)")
    ax.set_ylim(80, 100.5)
    ax.grid(alpha=0.3, which="both")
    ax.legend(loc="lower right")
    ax.set_title("dots: the SVM's own threshold (0)")
    return fig


def montage_figure(images: Sequence[np.ndarray], subtypes: Sequence[str], per_row: int = 6):
    """A fig. 5.1(b)-like montage: one row per subtype."""
    import matplotlib.pyplot as plt

    kinds = [s for s in ("light_meat", "dark_meat", "shell_inner", "shell_outer") if s in set(subtypes)]
    kinds = kinds or sorted(set(subtypes))
    fig, axes = plt.subplots(len(kinds), per_row, figsize=(1.6 * per_row, 1.6 * len(kinds)), squeeze=False)
    for r, kind in enumerate(kinds):
        idx = [i for i, s in enumerate(subtypes) if s == kind][:per_row]
        for c in range(per_row):
            ax = axes[r, c]
            ax.axis("off")
            if c < len(idx):
                ax.imshow(images[idx[c]], cmap="gray", vmin=0, vmax=255)
        axes[r, 0].set_title(kind, fontsize=8, loc="left")
    fig.tight_layout()
    return fig


def grid_edge_notes(result: dict[str, Any]) -> list[str]:
    """Methods whose C or g was at the top or bottom of its CV grid in more than half the trials.

    Parameters
    ----------
    result : dict
        Output of :func:`foodvision.walnut.protocol.evaluate`.

    Returns
    -------
    list of str
        One note per such method and parameter, e.g. ``"CS-GLCM: C = 100 (18 of 20)"``.
    """
    cfg, n = result.get("config", {}), max(int(result.get("n_trials", 0)), 1)
    notes = []
    methods = [("svm_rfe", "SVM-RFE", result.get("svm_rfe")), ("svm_all", "SVM (56)", result.get("svm_all"))]
    methods += [(f, FAMILY_TITLES.get(f, f), v) for f, v in result.get("families", {}).items()]
    for _key, name, summary in methods:
        if not summary:
            continue
        for par, grid in (("C", cfg.get("C_grid", ())), ("g", cfg.get("g_grid", ()))):
            if len(grid) < 2:
                continue
            chosen = summary["hyperparameters"][par]
            for edge in (min(grid), max(grid)):
                k = int(chosen.get(str(float(edge)), 0))
                if 2 * k > n:
                    notes.append(f"{name}: {par} = {edge:g} ({k} of {n})")
    return notes


def print_tables(console: Any, result: dict[str, Any]) -> None:
    """Print tables 5.3-5.5 with rich."""
    from rich.table import Table

    titles = {"table_5_3": "Table 5.3: SVM-RFE against all features",
              "table_5_4": "Table 5.4: each feature family alone",
              "table_5_5": "Table 5.5: features most often in the SVM-RFE top set",
              "table_5_5_families": "Table 5.5: families in the top set",
              "confusion": "Confusion matrices, summed over trials (table 5.2)"}
    for key, (h, rows) in table_rows(result).items():
        t = Table(title=titles[key])
        for col in h:
            t.add_column(col)
        for row in rows:
            t.add_row(*[str(v) for v in row])
        console.print(t)
    edges = grid_edge_notes(result)
    if edges:
        console.print("CV choice at the edge of its grid in most trials (try --c-grid/--g-grid): " + "; ".join(edges))


def write_report(result: dict[str, Any], folder: str | os.PathLike, *, title: str = "Walnut shell/meat evaluation "
                 "(section 5.5)", dataset: Any = None, overwrite: bool = False) -> Path:
    """Write ``index.html``, its figures and ``results.json`` into ``folder``.

    Parameters
    ----------
    result : dict
        From :func:`foodvision.walnut.protocol.evaluate`.
    folder : path-like
        Created if missing; an existing report there is an error unless
        ``overwrite``.
    dataset : WalnutDataset, optional
        For the composition table and the image montage.
    overwrite : bool

    Returns
    -------
    Path of ``index.html``.
    """
    folder = Path(folder)
    if (folder / "index.html").exists() and not overwrite:
        raise FileExistsError(f"'{folder / 'index.html'}' exists: choose another --out or pass --force")
    rep = HtmlReport(folder, title)
    n = result["n_samples"]
    rep.paragraph(f"{n} fragments ({result['n_shell']} shell, {result['n_meat']} meat), {result['n_trials']} "
                  f"stratified 2/3-1/3 splits (seed {result['seed']}); standardisation on the training split; C and "
                  "gamma by 3-fold cross-validation inside the training split; SVM-RFE (eq. 5.20) with gamma = 1/k "
                  "at every stage.  Our numbers are on the left, the dissertation's on the right (percent).")
    if dataset is not None:
        rep.heading("Samples (table 5.1)")
        counts = dataset.counts()
        rep.table(["subtype", "count"], [[k, v] for k, v in counts.items()])
        if dataset.meta.get("generator"):
            g = dataset.meta["generator"]
            rep.paragraph(f"Synthetic images from {g.get('name')} version {g.get('version')}, seed {g.get('seed')}, "
                          f"difficulty {g.get('parameters', {}).get('difficulty')}, "
                          f"{dataset.mm_per_px} mm per pixel.", note=True)
        kinds = [s or lab for s, lab in zip(dataset.subtypes, dataset.labels)]
        pick = [i for k in dict.fromkeys(kinds) for i in [j for j, kk in enumerate(kinds) if kk == k][:6]]
        if pick:
            rep.figure(montage_figure([dataset.image(i) for i in pick], [kinds[i] for i in pick]), "samples",
                       "Backlit images (compare fig. 5.1b): rows light meat, dark meat, shell inner side up, "
                       "shell outer side up.")
    tabs = table_rows(result)
    rep.heading("Table 5.3: SVM with and without SVM-RFE")
    rep.table(*tabs["table_5_3"])
    rep.heading("Table 5.4: each feature family alone")
    rep.table(*tabs["table_5_4"])
    rep.heading("Table 5.5: the SVM-RFE top features")
    rep.table(*tabs["table_5_5"])
    rep.table(*tabs["table_5_5_families"])
    rep.paragraph("The text's top 6 (table 5.5): " + ", ".join(REFERENCE["top6"]) + ".", note=True)
    rep.heading("Figure 5.8: accuracy against the number of features")
    rep.figure(curve_figure(result), "fig_5_8", "Training (+1 std) and test (-1 std) accuracy of the stage SVMs of "
               "one SVM-RFE elimination per trial.  Text: test accuracy > 99 % from 5 to 34 features, training "
               "100 % from 6 features.")
    rep.heading("Confusion matrices (table 5.2), summed over the trials")
    rep.table(*tabs["confusion"])
    rep.heading("Shell recall against meat loss")
    rep.figure(recall_figure(result), "shell_recall", "Pooled test decision values of all trials; a sorter picks "
               "its threshold on this curve for a target shell recall.")
    rep.heading("Hyper-parameters chosen by cross-validation (times over the trials)")
    hrows = []
    for key, name in [("svm_rfe", "SVM-RFE"), ("svm_all", "SVM (56)")] + [
            (f, FAMILY_TITLES.get(f, f)) for f in result.get("families", {})]:
        hp = (result[key] if key in ("svm_rfe", "svm_all") else result["families"][key])["hyperparameters"]
        hrows.append([name, ", ".join(f"{c}: {n}" for c, n in hp["C"].items()),
                      ", ".join(f"{g}: {n}" for g, n in hp["g"].items())])
    rep.table(["method", "C", "g (gamma = g / k)"], hrows)
    edges = grid_edge_notes(result)
    if edges:
        rep.paragraph("At the edge of the CV grid in more than half of the trials (a wider grid, "
                      "`evaluate --c-grid/--g-grid`, may change these rows): " + "; ".join(edges) + ".")
    leak = result["standardisation_leak"]
    rep.heading("Standardisation leak")
    rep.paragraph(f"SVM on all 56 features, same C and gamma: standardised with the training split "
                  f"{_pm(leak['svm_all_accuracy_train_standardised'])} %, with the whole set as in the text "
                  f"{_pm(leak['svm_all_accuracy_whole_set_standardised'])} % "
                  f"(difference {100 * leak['difference_mean']:+.2f} points).")
    rep.paragraph(f"Protocol time: {result['seconds']:.1f} s.")
    atomic_write_json(folder / "results.json", result, overwrite=overwrite)
    return rep.write(overwrite=overwrite)
