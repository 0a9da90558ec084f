"""``foodvision demo`` section: synthetic backlit walnut, texture features, SVM-RFE, protocol of 5.5."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any


def run(console: Any, out: Path, seed: int, quick: bool) -> dict:
    """Generate a small synthetic set, run a few protocol trials, print tables, write a report and a model.

    Quick: a quarter of table 5.1's composition (212 fragments) and 5 trials;
    full: the whole composition (851) and 20 trials.
    """
    from foodvision.sim.walnut import DEFAULT_COUNTS, GeneratorConfig
    from foodvision.walnut.dataset import synthesize
    from foodvision.walnut.model import train_model
    from foodvision.walnut.protocol import ProtocolConfig, evaluate
    from foodvision.walnut.report import print_tables, write_report

    out = Path(out)
    scale, trials = (0.25, 5) if quick else (1.0, 20)
    counts = {k: max(1, round(v * scale)) for k, v in DEFAULT_COUNTS.items()}
    t0 = time.perf_counter()
    ds = synthesize(seed, GeneratorConfig(counts=counts))
    t_gen = time.perf_counter() - t0
    F = ds.features(n_jobs=2)
    t_feat = time.perf_counter() - t0 - t_gen
    console.print(f"{len(ds)} synthetic backlit fragments ({', '.join(f'{k} {v}' for k, v in ds.counts().items())}):"
                  f" generated in {t_gen:.1f} s, 56 features each in {t_feat:.1f} s")
    res = evaluate(F, ds.labels, config=ProtocolConfig(n_trials=trials), seed=seed, n_jobs=2)
    print_tables(console, res)
    report = write_report(res, out / "report", dataset=ds)
    model = train_model(F, ds.labels, n_features=6, seed=seed, mm_per_px=ds.mm_per_px)
    model.save(out / "walnut-model.skops")
    thr = model.threshold_for_shell_recall(0.99)
    console.print(f"report: {report}; model {out / 'walnut-model.skops'} features {', '.join(model.feature_names)}; "
                  f"threshold for 99 % shell recall (out-of-fold) {thr:+.3f}")

    def ms(d: dict) -> dict:
        return {k: round(100 * d[k]["mean"], 2) for k in ("accuracy", "shell_accuracy", "meat_accuracy")}

    return {"n_fragments": len(ds), "trials": trials, "svm_rfe_percent": ms(res["svm_rfe"]),
            "svm_all_percent": ms(res["svm_all"]),
            "family_accuracy_percent": {f: round(100 * v["accuracy"]["mean"], 2) for f, v in res["families"].items()},
            "top_features": [t["name"] for t in res["top_features"][:6]], "protocol_seconds": res["seconds"],
            "model_features": list(model.feature_names), "model_sha256": model.sha256, "report": str(report)}
