"""Does acting on an estimate earn its keep? Each estimator setting against ``estimator=none``.

Reads navigation episodes only. Where a source holds episodes without an estimator beside
episodes with one, every setting with an estimator (its trust horizon as configured, ``auto``
included, and its belief) is paired with ``estimator=none`` on the very same episodes (seed,
episode, size, radius, controller) and the paired differences of agent collisions and of steps
are given with 95% bootstrap CIs over episodes.
"""

from __future__ import annotations

import io
import json

import numpy as np
import pandas as pd

from sabench.report import boot
from sabench.report.collect import Job
from sabench.report.render import markdown_table

#: Keys that pair an episode with its ``estimator=none`` twin.
PAIR_KEYS: tuple[str, ...] = ("seed", "episode", "size", "radius", "controller")
#: "As safe as": the upper 95% bound of the paired excess of agent collisions per episode.
SAFE_MARGIN = 0.01
#: The differences reported, (column of episodes.csv, label).
METRICS: tuple[tuple[str, str], ...] = (
    ("collisions_agent", "agent collisions per episode"),
    ("steps", "steps per episode"),
)


def _trust_labels(jobs: list[Job]) -> dict[str, str]:
    """Job name -> its trust horizon as configured (``auto (n)`` for a resolved one)."""
    out = {}
    for job in jobs:
        if job.path is None or not (job.path / "metadata.json").exists():
            continue
        meta = json.loads((job.path / "metadata.json").read_text())
        record = meta.get("trust_horizon") or {}
        value = record.get("value", meta.get("config", {}).get("trust_horizon"))
        out[job.name] = f"auto ({value})" if record.get("source") == "auto" else str(value)
    return out


def evidence(episodes: pd.DataFrame, jobs: list[Job], seed: int, n_boot: int) -> pd.DataFrame:
    """Per (size, estimator, trust horizon, belief): mean and paired difference against
    ``estimator=none`` of each metric, with 95% bootstrap CIs (empty without such a pairing)."""
    if "estimator" not in episodes or "none" not in set(episodes["estimator"]):
        return pd.DataFrame()
    if set(episodes["estimator"]) == {"none"}:
        return pd.DataFrame()
    eps = episodes.copy()
    labels = _trust_labels(jobs)
    eps["trust"] = [
        labels.get(job, str(value))
        for job, value in zip(eps["job"], eps["trust_horizon"], strict=True)
    ]
    belief = "controller.belief"
    if belief not in eps:
        eps[belief] = "distribution"
    eps[belief] = eps[belief].astype(str).str.strip('"').replace("-", "distribution")
    keys = [k for k in PAIR_KEYS if k in eps]
    base = eps[eps["estimator"] == "none"][[*keys, *(c for c, _ in METRICS)]]
    with_estimator = eps[eps["estimator"] != "none"]
    # Other swept keys (conformal.alpha, estimator.*) split the rows too.
    swept = [
        c
        for c in with_estimator.columns
        if "." in c and c not in (belief, "trust.source") and with_estimator[c].nunique() > 1
    ]
    rows = []
    columns: list[np.ndarray] = []
    for cell, g in with_estimator.groupby(
        ["size", "estimator", "trust", belief, *swept], sort=True
    ):
        size, name, trust, bel, *values = cell
        both = g.merge(base, on=keys, suffixes=("", "_none"))
        if both.empty:
            continue
        row: dict[str, object] = {
            "size": size,
            "estimator": name,
            "trust_horizon": trust,
            "belief": bel,
            **{k: str(v).strip('"') for k, v in zip(swept, values, strict=True)},
            "episodes": len(both),
        }
        for col, _ in METRICS:
            a = both[col].to_numpy(float)
            b = both[f"{col}_none"].to_numpy(float)
            d = a - b
            columns.append(d)
            row.update(
                {
                    col: a.mean(),
                    f"{col}_none": b.mean(),
                    f"{col}_diff": d.mean(),
                    f"{col}_diff_lo": np.nan,
                    f"{col}_diff_hi": np.nan,
                }
            )
        rows.append(row)
    # Every interval at once: each setting's pairs resampled (sabench.report.boot).
    bounds = iter(boot.intervals(columns, seed, n_boot))
    for row in rows:
        for col, _ in METRICS:
            row[f"{col}_diff_lo"], row[f"{col}_diff_hi"] = next(bounds)
    return pd.DataFrame(rows)


def evidence_markdown(table: pd.DataFrame) -> str:
    """The evidence table: each setting minus ``estimator=none`` on the same episodes."""
    out = io.StringIO()
    out.write("## Acting on estimates against no estimator (paired episodes)\n\n")
    out.write(
        "Each estimator setting minus `estimator=none` on the very same episodes: mean "
        "[95% bootstrap CI over episodes]. An estimate earns its keep where it is as safe as no "
        f"estimator (the paired excess of agent collisions has an upper bound <= {SAFE_MARGIN} "
        "per episode) and reaches the goal faster (the difference of steps has an upper bound "
        "below 0). `auto (n)`: "
        "`trust_horizon=auto`, resolved to n from the estimator's calibration.\n\n"
    )
    swept = [c for c in table.columns if "." in c]
    rows = []
    for _, r in table.iterrows():
        keeps = r.collisions_agent_diff_hi <= SAFE_MARGIN and r.steps_diff_hi < 0
        rows.append(
            [
                int(r["size"]),
                r.estimator,
                r.trust_horizon,
                r.belief,
                *[r[c] for c in swept],
                f"{r.collisions_agent:.3f}",
                f"{r.collisions_agent_diff:+.3f} [{r.collisions_agent_diff_lo:+.3f}, "
                f"{r.collisions_agent_diff_hi:+.3f}]",
                f"{r.steps:.2f}",
                f"{r.steps_diff:+.2f} [{r.steps_diff_lo:+.2f}, {r.steps_diff_hi:+.2f}]",
                "yes" if keeps else "no",
            ]
        )
    out.write(
        markdown_table(
            [
                "size",
                "estimator",
                "trust_horizon",
                "belief",
                *swept,
                "agent collisions",
                "minus none",
                "steps",
                "minus none",
                "earns its keep",
            ],
            rows,
        )
    )
    out.write("\nEvery cell is in `trust_evidence.csv`.\n\n")
    return out.getvalue()
