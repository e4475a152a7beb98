"""Leave-one-group-out cross-validation of the attitude node's settings on BROAD.

    python -m relloc_filters.cv_attitude --broad ../shared/data/broad --out bench/results
    python -m relloc_filters.cv_attitude --broad DIR --grid small   # fewer candidates

Every candidate setting (noise figures, extension time constants, magnetic-disturbance
gates; :data:`GRID`) is an override of :data:`STUDY_BASE` on top of attitude_node's
configuration (config/attitude_node.yaml, :func:`load_node_config`), run unchanged on
every trial (gains
designed for the YAML's sample rate, scaled by Δt/Δt_nom at BROAD's 285.7 Hz, exactly as
the node would run on that IMU). Score: BROAD's official 9D total RMSE (no alignment),
mean of per-trial values; the heading-aligned (``hc``) figure is reported beside it.

Folds: the trial's most specific group of trials.json — its disturbance kind for disturbed
trials (tapping, vibration, stationary_magnet, attached_magnet, office_environment,
mixed), its motion kind for undisturbed ones (rotation, translation, combined); a trial
without groups is its own fold. For each fold the candidate with the best mean over the
*other* folds' trials is chosen and scored on the fold's trials; the cross-validated figure
is the mean over all trials of those out-of-fold scores. The in-sample figure is that of
the candidate best on all trials — the one shipped in the YAML/presets (checked). Results are cached
per (candidate, trial) in ``attitude_cv_cache.json`` so that an interrupted study resumes.

Writes ``attitude_cv.json`` and ``attitude_cv.md`` into ``--out``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

from relloc_filters.bench_attitude import json_default
from relloc_filters.core.attitude.broad import (
    BroadTrial,
    list_trials,
    trial_groups,
    try_load_trial,
)
from relloc_filters.core.attitude.evaluate import attitude_errors
from relloc_filters.core.attitude.rincf_fast import RincfFast
from relloc_filters.core.attitude.service import (
    AttitudeServiceConfig,
    filter_from_settings,
    load_node_config,
    node_settings,
)

ROOT = Path(__file__).resolve().parents[2]
MOTION = ("rotation", "translation", "combined")
DISTURBANCE = (
    "tapping",
    "vibration",
    "stationary_magnet",
    "attached_magnet",
    "office_environment",
    "mixed",
)

#: Values every candidate starts from, for each setting that some candidate varies (so a
#: candidate's complete settings do not depend on the YAML being studied; the YAML is
#: then set to the winner, which :func:`main` checks: ``shipped_is_best``).
STUDY_BASE: dict[str, Any] = {
    "gyro_noise_density": 1.2e-4,  # measured on BROAD trial 01's rest phase
    "gyro_bias_random_walk": 5e-6,
    "acc_noise_density": 0.006,
    "mag_noise_density": 0.05,
    "mag_field_norm": 50.0,
    "mag_mode": "adaptive",
    "norm_tol": 0.15,
    "dip_tol_deg": 8.0,
    "acc_lowpass_tau": 3.0,
    "recovery_gain": 3.0,
}

#: Candidates: overrides of :data:`STUDY_BASE` (``{}`` = the base itself). One setting at
#: a time around the base, in the directions a first look at the trials suggested.
GRID: dict[str, list[dict[str, Any]]] = {
    "small": [
        {},
        {"gyro_bias_random_walk": 2e-5},
        {"gyro_bias_random_walk": 2e-6},
        {"acc_noise_density": 0.012},
        {"acc_noise_density": 0.003},
        {"mag_noise_density": 0.025},
        {"mag_noise_density": 0.1},
        {"mag_mode": "fixed"},
        {"norm_tol": 0.1, "dip_tol_deg": 5.0},
        {"norm_tol": 0.2, "dip_tol_deg": 10.0},
        {"ref_band": 1.0},
        {"ref_tau": 300.0},
        {"recovery_gain": 1.0},
        {"mag_mode": "fixed", "norm_tol": 0.1, "dip_tol_deg": 5.0},
        {"mag_mode": "fixed", "norm_tol": 0.2, "dip_tol_deg": 10.0},
    ],
}


#: Candidate families compared as a whole (each by its own leave-one-group-out CV: the
#: selection within the family is cross-validated, so is the family's figure). A change
#: of the shipped detector needs its family's CV figure no worse than the shipped
#: setting's, official and heading-aligned (the rule of issue 18's round 5).
_DETECTOR_KEYS = {"norm_tol", "dip_tol_deg", "ref_band", "ref_tau", "recovery_gain"}
FAMILIES: dict[str, Any] = {
    "fixed gates (norm/dip against the start-up field), tolerances": lambda s: (
        s.get("mag_mode") == "fixed" and set(s) <= {"mag_mode", "norm_tol", "dip_tol_deg"}
    ),
    "adaptive detector (MagDisturbance), tolerances/reference/recovery": lambda s: (
        s.get("mag_mode", "adaptive") == "adaptive" and set(s) <= _DETECTOR_KEYS
    ),
}


def family_cv(
    results: dict[str, dict[str, dict[str, float]]], folds: dict[str, str]
) -> dict[str, dict[str, Any]]:
    """:func:`cross_validate` restricted to each family of :data:`FAMILIES`."""
    out: dict[str, dict[str, Any]] = {}
    for name, member in FAMILIES.items():
        sub = {k: v for k, v in results.items() if member(json.loads(k))}
        if sub:
            cv = cross_validate(sub, folds)
            cv["candidates"] = sorted(sub)
            out[name] = cv
    return out


def fold_of(name: str, groups: tuple[str, ...]) -> str:
    """The cross-validation fold of a trial (module docstring)."""
    for g in DISTURBANCE + MOTION:
        if g in groups:
            return g
    return name


def spec_key(spec: dict[str, Any]) -> str:
    """Stable text key of a candidate (sorted JSON of its overrides)."""
    return json.dumps(spec, sort_keys=True)


def score_trial(f: RincfFast, trial: BroadTrial) -> dict[str, float]:
    """Official and heading-aligned BROAD 9D metrics of one filter run (batch path)."""
    run = f.run(trial.t, trial.gyro, trial.acc, trial.mag)
    m = attitude_errors(run.q_wxyz, trial.q_ref, trial.movement, compensate_heading=False)
    hc = attitude_errors(run.q_wxyz, trial.q_ref, trial.movement, compensate_heading=True)
    return {
        "total_rmse_deg": m["total_rmse_deg"],
        "heading_rmse_deg": m["heading_rmse_deg"],
        "inclination_rmse_deg": m["inclination_rmse_deg"],
        "total_hc_rmse_deg": hc["total_rmse_deg"],
        "mag_disturbed_fraction": float(np.mean(run.mag_disturbed)),
        "us_per_update": run.seconds_per_update * 1e6,
    }


def _job(args: tuple[str, str, dict[str, Any]]) -> tuple[str, str, dict[str, float] | None]:
    key, path, settings = args
    trial = try_load_trial(path)
    if trial is None:
        return key, Path(path).stem, None
    f = filter_from_settings(settings)
    assert isinstance(f, RincfFast)
    return key, trial.name, score_trial(f, trial)


def evaluate(
    root: Path,
    specs: list[dict[str, Any]],
    base: AttitudeServiceConfig,
    cache_path: Path,
    jobs: int,
) -> tuple[dict[str, dict[str, dict[str, float]]], list[str]]:
    """Per-candidate, per-trial metrics (cached); returns (results, skipped files)."""
    cache: dict[str, dict[str, dict[str, float]]] = {}
    if cache_path.is_file():
        try:
            cache = json.loads(cache_path.read_text())
        except ValueError:
            cache = {}
    base_settings = {**node_settings(base), **STUDY_BASE}
    paths = list_trials(root)
    tasks = []
    full_keys = {}
    for spec in specs:
        # cached by the complete settings, so that a changed YAML never reuses old runs
        key = spec_key({**base_settings, **spec})
        full_keys[spec_key(spec)] = key
        done = cache.setdefault(key, {})
        tasks += [(key, str(p), {**base_settings, **spec}) for p in paths if p.stem not in done]
    skipped: set[str] = set()
    t0 = time.monotonic()
    label = {v: k for k, v in full_keys.items()}
    with ProcessPoolExecutor(max_workers=jobs) as pool:
        for i, (key, name, m) in enumerate(pool.map(_job, tasks), start=1):
            if m is None:
                skipped.add(name)
                continue
            cache[key][name] = m
            cache_path.write_text(json.dumps(cache))
            print(
                f"[{i}/{len(tasks)} {time.monotonic() - t0:6.0f} s] {label[key][:60]:60s} "
                f"{name[:36]:36s} {m['total_rmse_deg']:6.2f}° hc {m['total_hc_rmse_deg']:5.2f}°",
                file=sys.stderr,
                flush=True,
            )
    names = [p.stem for p in paths if p.stem not in skipped]
    results = {k: {n: cache[fk][n] for n in names} for k, fk in full_keys.items()}
    return results, sorted(skipped)


def cross_validate(
    results: dict[str, dict[str, dict[str, float]]],
    folds: dict[str, str],
    metric: str = "total_rmse_deg",
) -> dict[str, Any]:
    """Leave-one-fold-out selection over the candidates (module docstring)."""
    keys = list(results)
    trials = sorted(folds)
    per = {k: {t: results[k][t][metric] for t in trials} for k in keys}

    def mean_over(k: str, ts: list[str]) -> float:
        return float(np.mean([per[k][t] for t in ts]))

    best_all = min(keys, key=lambda k: mean_over(k, trials))
    out_of_fold: dict[str, float] = {}
    out_of_fold_hc: dict[str, float] = {}
    chosen: dict[str, str] = {}
    for fold in sorted(set(folds.values())):
        test = [t for t in trials if folds[t] == fold]
        train = [t for t in trials if folds[t] != fold]
        k = min(keys, key=lambda c: mean_over(c, train)) if train else best_all
        chosen[fold] = k
        for t in test:
            out_of_fold[t] = per[k][t]
            out_of_fold_hc[t] = results[k][t]["total_hc_rmse_deg"]
    return {
        "best_in_sample": best_all,
        "in_sample_total_rmse_deg": mean_over(best_all, trials),
        "in_sample_total_hc_rmse_deg": float(
            np.mean([results[best_all][t]["total_hc_rmse_deg"] for t in trials])
        ),
        "cv_total_rmse_deg": float(np.mean(list(out_of_fold.values()))),
        "cv_total_hc_rmse_deg": float(np.mean(list(out_of_fold_hc.values()))),
        "chosen_per_fold": chosen,
        "cv_per_trial": out_of_fold,
        "candidate_means": {
            k: {
                "total_rmse_deg": mean_over(k, trials),
                "total_hc_rmse_deg": float(
                    np.mean([results[k][t]["total_hc_rmse_deg"] for t in trials])
                ),
            }
            for k in keys
        },
    }


def markdown(res: dict[str, Any]) -> str:
    cv = res["cv"]
    lines = [
        "# Attitude node settings by leave-one-group-out cross-validation on BROAD",
        "",
        f"{len(res['trials'])} trials, {len(res['folds_used'])} folds "
        f"({', '.join(res['folds_used'])}); BROAD 9D total RMSE [deg], mean of per-trial "
        "values; official = no alignment, hc = one constant heading offset per trial removed.",
        "",
        "| | official | hc |",
        "|---|---|---|",
        f"| in-sample (best candidate on all trials) | {cv['in_sample_total_rmse_deg']:.2f} "
        f"| {cv['in_sample_total_hc_rmse_deg']:.2f} |",
        f"| cross-validated (chosen without the trial's group) | {cv['cv_total_rmse_deg']:.2f} "
        f"| {cv['cv_total_hc_rmse_deg']:.2f} |",
        "",
        f"Best on all trials: `{cv['best_in_sample']}` (overrides of the study base "
        f"`{json.dumps(res['study_base'])}`); the shipped YAML is that setting: "
        f"{res['shipped_is_best']}.",
        "",
        "Chosen per fold: " + "; ".join(f"{f}: `{k}`" for f, k in cv["chosen_per_fold"].items()),
        "",
        "| candidate (overrides of the node YAML) | official | hc |",
        "|---|---|---|",
    ]
    for k, v in sorted(cv["candidate_means"].items(), key=lambda kv: kv[1]["total_rmse_deg"]):
        lines.append(f"| `{k}` | {v['total_rmse_deg']:.2f} | {v['total_hc_rmse_deg']:.2f} |")
    shipped = res.get("shipped_candidate")
    if shipped is not None:
        m = cv["candidate_means"][shipped]
        fam_of = [n for n, f in res.get("families", {}).items() if shipped in f["candidates"]]
        lines += [
            "",
            f"Shipped (node YAML and presets): `{shipped}`, {m['total_rmse_deg']:.2f} / "
            f"{m['total_hc_rmse_deg']:.2f} on all trials; family: {', '.join(fam_of) or '—'}.",
        ]
    fam = res.get("families", {})
    if fam:
        lines += [
            "",
            "Families (each cross-validated on its own: chosen per fold within the family):",
            "",
            "| family | candidates | in-sample official / hc | cv official / hc | best |",
            "|---|---|---|---|---|",
        ]
        for name, f in fam.items():
            lines.append(
                f"| {name} | {len(f['candidates'])} | {f['in_sample_total_rmse_deg']:.2f} / "
                f"{f['in_sample_total_hc_rmse_deg']:.2f} | {f['cv_total_rmse_deg']:.2f} / "
                f"{f['cv_total_hc_rmse_deg']:.2f} | `{f['best_in_sample']}` |"
            )
    lines += ["", "Per trial (official total RMSE [deg]): in-sample best, cross-validated", ""]
    lines += ["| trial | fold | in-sample | cv |", "|---|---|---|---|"]
    shipped = res["per_trial"][cv["best_in_sample"]]
    for t in res["trials"]:
        lines.append(
            f"| {t} | {res['folds'][t]} | {shipped[t]['total_rmse_deg']:.2f} | "
            f"{cv['cv_per_trial'][t]:.2f} |"
        )
    lines.append("")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--broad", type=Path, default=ROOT.parent / "shared" / "data" / "broad")
    p.add_argument("--out", type=Path, default=ROOT / "bench" / "results")
    p.add_argument("--grid", default="small", choices=sorted(GRID))
    p.add_argument("--params-file", type=Path, default=None, help="node YAML (default: shipped)")
    p.add_argument("--jobs", type=int, default=2)
    args = p.parse_args(argv)
    if not args.broad.is_dir() or not list_trials(args.broad):
        print(f"no BROAD trials under {args.broad}", file=sys.stderr)
        return 1
    base = load_node_config(args.params_file)
    specs = GRID[args.grid]
    args.out.mkdir(parents=True, exist_ok=True)
    t0 = time.time()
    results, skipped = evaluate(
        args.broad, specs, base, args.out / "attitude_cv_cache.json", args.jobs
    )
    groups = trial_groups(args.broad)
    names = list(next(iter(results.values())))
    folds = {n: fold_of(n, groups.get(n, ())) for n in names}
    cv = cross_validate(results, folds)
    res = {
        "description": __doc__,
        "node_settings": node_settings(base),
        "grid": args.grid,
        "trials": names,
        "skipped": skipped,
        "folds": folds,
        "folds_used": sorted(set(folds.values())),
        "cv": cv,
        "families": family_cv(results, folds),
        "study_base": STUDY_BASE,
        "shipped_is_best": node_settings(base)
        == {**node_settings(base), **STUDY_BASE, **json.loads(cv["best_in_sample"])},
        "shipped_candidate": next(
            (
                k
                for k in results
                if {**node_settings(base), **STUDY_BASE, **json.loads(k)} == node_settings(base)
            ),
            None,
        ),
        "per_trial": results,
        "wall_time_s": time.time() - t0,
    }
    (args.out / "attitude_cv.json").write_text(json.dumps(res, indent=1, default=json_default))
    md = markdown(res)
    (args.out / "attitude_cv.md").write_text(md)
    print(md)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
