"""What situational awareness is worth in the loop: each estimator against none, per regime.

Reads navigation episodes (``experiment=awareness``, ``awareness_region`` and their smoke:
regimes of sensing (``conf/regime/``), sizes, estimators, risk budgets ``controller.max_risk``
and beliefs). Each job's cell is (regime, size, estimator, budget, belief, seed); the regime is
read from the episodes' own columns (radius, sensing, sensing_k, detect_prob, sensing_delay), the
budget and the belief from the job's config. Every estimator cell is paired with the
``estimator=none`` cell of the same controller, regime, size, budget and seed on the very same
episodes (none has no belief: it is paired with every belief).

An end-to-end policy (a controller that runs only with ``estimator=none``, such as
``controller=recurrent_ppo``, whose memory is its own) is a cell of its own controller, budget
``-`` (it has none); its paired difference is from the study's controller (the one run with the
estimators, ``game``) with ``estimator=none`` and no budget (``eq. 9``) on the same episodes
(same seed, episode and world); on a seed where that was not run (the confirmation runs only the
budgets), with the loosest budget run.

``awareness.csv`` has one row per cell:

- ``collisions``, ``steps`` (agent collisions and steps per episode) with 95% bootstrap CIs over
  episodes (``_lo``, ``_hi``);
- ``collisions_diff``, ``steps_diff``: the paired difference from ``none`` (estimator minus
  none) with 95% paired bootstrap CIs (empty for ``none`` itself);
- ``oracle_share`` = ``(C_none - C_est) / (C_none - C_oracle)``, the share of the oracle's
  benefit the estimator earns, with the oracle of the same cell (its distribution belief where
  the cell has no oracle of that belief); empty where the oracle's own paired difference has a
  CI that does not lie below 0 (no benefit to share).

The checks (:func:`checks`) are the questions the study asks, each decided on one seed and
confirmed on another where the source holds two (``seed=0,1``); with one seed they say
"selection only". "As safe as none" is an upper 95% bound of the paired excess of collisions of
at most :data:`SAFE_EXCESS` per episode; "faster" a CI of the paired steps below 0; "safer" a CI
of the paired collisions below 0.
"""

from __future__ import annotations

import io
from collections.abc import Callable
from dataclasses import dataclass
from functools import partial
from pathlib import Path

import numpy as np
import pandas as pd

from sabench.report import boot, drawer
from sabench.report.collect import Job, job_config, setting_text
from sabench.report.render import markdown_table

#: The estimators that learn or infer from sightings (the oracle reads the true policy).
LEARNED: tuple[str, ...] = ("kalman", "gru", "goal")
#: "As safe as none": the largest upper 95% bound of the paired excess of collisions per episode.
SAFE_EXCESS = 0.005
#: Steps the periodic check allows above none's.
STEPS_SLACK = 0.5
#: The cell's keys, in the table's order.
CELL: tuple[str, ...] = ("regime", "size", "controller", "estimator", "budget", "belief", "seed")
#: The episodes that pair: same episode of the same seed (the world too, where the episodes
#: have its ``map_id``).
PAIR: tuple[str, ...] = ("episode", "map_id")
#: The budget of a controller without ``controller.max_risk`` (an end-to-end policy).
NO_BUDGET = "-"
#: The budget an end-to-end policy is paired at: the study's controller without a budget.
UNBUDGETED = "eq. 9"
#: The episodes' columns a regime is read from (:func:`regime_label`).
LABELLED: tuple[str, ...] = ("radius", "sensing", "sensing_k", "detect_prob", "sensing_delay")


def regime_label(radius: int, sensing: str, k: object, detect: float, delay: int) -> str:
    """``fixed, r=3``, ``periodic k=2, r=3``, ``detect_prob 0.8, r=3``, ``delay 1, r=3``..."""
    parts = []
    if sensing == "periodic":
        parts.append(f"periodic k={int(float(str(k)))}")
    elif sensing != "fixed":
        parts.append(str(sensing))
    if float(detect) < 1.0:
        parts.append(f"detect_prob {float(detect):g}")
    if int(delay) > 0:
        parts.append(f"delay {int(delay)}")
    return f"{' '.join(parts) or 'fixed'}, r={int(radius)}"


def _job_settings(jobs: list[Job]) -> dict[str, tuple[str, str]]:
    """Job name -> (budget, belief) as the table shows them (``eq. 9`` for no budget)."""
    out = {}
    for job in jobs:
        cfg = job_config(job)
        if not cfg:
            continue
        belief = setting_text(cfg.get("controller.belief", '"distribution"'))
        if "controller.max_risk" not in cfg and cfg.get("controller.name", '"game"') != '"game"':
            out[job.name] = (NO_BUDGET, belief)  # a controller without a risk budget
            continue
        budget = setting_text(cfg.get("controller.max_risk", "null"))
        out[job.name] = (UNBUDGETED if budget in ("null", "-") else budget, belief)
    return out


def applies(episodes: pd.DataFrame, jobs: list[Job]) -> bool:
    """Whether the source is an awareness study: estimators beside none, and more than one
    regime or budget (where the plain trust evidence's pairing would be ambiguous)."""
    return _study(episodes, jobs) is not None


def _study(episodes: pd.DataFrame, jobs: list[Job]) -> pd.DataFrame | None:
    """The episodes' :func:`_labels` where the source is an awareness study (else None)."""
    if episodes.empty or "estimator" not in episodes:
        return None
    names = set(episodes["estimator"].unique())
    if "none" not in names or names == {"none"}:
        return None
    labels = _labels(episodes, jobs)
    cells = pd.concat([episodes[["estimator", "size", "seed"]], labels], axis=1)
    none = cells[cells["estimator"] == "none"]
    varies = len(none.drop_duplicates(["regime", "budget", "size", "seed"])) > len(
        none.drop_duplicates(["size", "seed"])
    )
    return labels if varies else None


def _labels(episodes: pd.DataFrame, jobs: list[Job]) -> pd.DataFrame:
    """The regime, budget and belief of every episode (index: the episodes'), each computed
    once per distinct setting rather than once per episode."""
    settings = _job_settings(jobs)
    n = len(episodes)
    frame = pd.DataFrame(
        {
            "radius": episodes["radius"],
            # Results written before a column existed had its default.
            "sensing": episodes["sensing"] if "sensing" in episodes else ["fixed"] * n,
            "k": episodes["sensing_k"] if "sensing_k" in episodes else [""] * n,
            "detect": episodes["detect_prob"] if "detect_prob" in episodes else [1.0] * n,
            "delay": episodes["sensing_delay"] if "sensing_delay" in episodes else [0] * n,
            "job": episodes["job"],
            "estimator": episodes["estimator"],
        },
        index=episodes.index,
    )
    # Numbered in the order they first appear: the first row of each is its label's place.
    codes = frame.groupby(list(frame.columns), dropna=False, sort=False).ngroup().to_numpy()
    firsts = frame[~pd.Series(codes).duplicated().to_numpy()]
    regime = [
        regime_label(r, s, kk, p, d)
        for r, s, kk, p, d in zip(
            firsts["radius"],
            firsts["sensing"],
            firsts["k"],
            firsts["detect"],
            firsts["delay"],
            strict=True,
        )
    ]
    budget = [settings.get(j, ("eq. 9", ""))[0] for j in firsts["job"]]
    belief = [
        "-" if e == "none" else settings.get(j, ("", "distribution"))[1]
        for j, e in zip(firsts["job"], firsts["estimator"], strict=True)
    ]
    return pd.DataFrame(
        {
            "regime": np.array(regime, dtype=object)[codes],
            "budget": np.array(budget, dtype=object)[codes],
            "belief": np.array(belief, dtype=object)[codes],
        },
        index=episodes.index,
    )


def table(episodes: pd.DataFrame, jobs: list[Job], seed: int, n_boot: int = 1000) -> pd.DataFrame:
    """``awareness.csv`` (module docstring); empty where the source is no awareness study."""
    labels = _study(episodes, jobs)
    if labels is None:
        return pd.DataFrame()
    metrics = (("collisions", "collisions_agent"), ("steps", "steps"))
    # The columns the table reads (the whole episodes table would be copied at every merge).
    pair = [c for c in PAIR if c in episodes]
    needed = [*(c for c in CELL if c in episodes), *pair, *(col for _, col in metrics)]
    eps = episodes[list(dict.fromkeys(needed))].assign(
        regime=labels["regime"].tolist(),
        budget=labels["budget"].tolist(),
        belief=labels["belief"].tolist(),
    )
    rows: list[dict[str, object]] = []
    none = eps[eps["estimator"] == "none"]
    twin_keys = ["controller", "regime", "size", "budget", "seed"]
    twins = {key: g for key, g in none.groupby(twin_keys, sort=False)}
    # The study's controller: the one run with the estimators (an end-to-end policy pairs with
    # its none cells).
    studied = sorted(set(eps.loc[eps["estimator"] != "none", "controller"]))
    reference = "game" if "game" in studied else (studied[0] if studied else None)
    columns: list[np.ndarray] = []
    slots: list[tuple[dict[str, object], str]] = []
    for cell, g in eps.groupby(list(CELL), sort=True):
        row: dict[str, object] = dict(zip(CELL, cell, strict=True))
        row["episodes"] = len(g)
        for name, col in metrics:
            values = g[col].to_numpy(float)
            row[name] = float(values.mean())
            row[f"{name}_lo"] = row[f"{name}_hi"] = np.nan
            columns.append(values)
            slots.append((row, name))
        end_to_end = row["estimator"] == "none" and row["controller"] not in studied
        if row["estimator"] != "none" or (end_to_end and reference is not None):
            if end_to_end:  # the study's none without a budget, else at its loosest budget
                same = (row["regime"], row["size"])
                runs = [k for k in twins if k[0] == reference and k[1:3] == same]
                runs = [k for k in runs if k[4] == row["seed"]]
                runs.sort(key=lambda k: -1.0 if k[3] == UNBUDGETED else -float(k[3]))
                twin = twins[runs[0]] if runs else None
            else:
                twin = twins.get(
                    (row["controller"], row["regime"], row["size"], row["budget"], row["seed"])
                )
            both = g.merge(
                twin if twin is not None else none.iloc[:0],
                on=pair,
                suffixes=("", "_none"),
            )
            row["paired"] = len(both)
            if len(both):
                for name, col in metrics:
                    d = both[col].to_numpy(float) - both[f"{col}_none"].to_numpy(float)
                    row[f"{name}_diff"] = float(d.mean())
                    row[f"{name}_diff_lo"] = row[f"{name}_diff_hi"] = np.nan
                    columns.append(d)
                    slots.append((row, f"{name}_diff"))
        rows.append(row)
    # Every interval at once: each cell's episodes and pairs resampled (sabench.report.boot).
    for (row, name), (lo, hi) in zip(slots, boot.intervals(columns, seed, n_boot), strict=True):
        row[f"{name}_lo"], row[f"{name}_hi"] = lo, hi
    out = pd.DataFrame(rows)
    out["_budget"] = [  # loosest first, no budget before all
        -2.0 if b == NO_BUDGET else -1.0 if b == UNBUDGETED else -float(b) for b in out["budget"]
    ]
    # The study's controller first, then the end-to-end policies (estimator none).
    out["_controller"] = [c != "game" for c in out["controller"]]
    order = ["regime", "size", "_controller", "controller", "estimator", "_budget", "belief"]
    out = out.sort_values([*order, "seed"])
    out = out.drop(columns=["_budget", "_controller"]).reset_index(drop=True)
    for col in ("paired", "collisions_diff", "collisions_diff_lo", "collisions_diff_hi"):
        if col not in out:
            out[col] = np.nan
    out["oracle_share"] = _shares(out)
    return out


def _shares(out: pd.DataFrame) -> list[float]:
    """``oracle_share`` of every row (NaN where it is not defined: module docstring): the
    estimator's paired difference over that of the first oracle row of its regime, size, budget,
    seed and belief (else of the distribution belief), where the oracle's CI lies below 0."""
    oracles: dict[tuple[object, ...], pd.Series] = {}
    for _, r in out[out["estimator"] == "oracle"].iterrows():
        oracles.setdefault((r["regime"], r["size"], r["budget"], r["seed"], r["belief"]), r)
    shares = []
    for _, row in out.iterrows():
        if row["estimator"] in ("none", "oracle") or pd.isna(row.get("collisions_diff")):
            shares.append(float("nan"))
            continue
        same = (row["regime"], row["size"], row["budget"], row["seed"])
        oracle = oracles.get((*same, row["belief"]), oracles.get((*same, "distribution")))
        if oracle is None or not float(oracle["collisions_diff_hi"]) < 0.0:
            shares.append(float("nan"))
        else:
            shares.append(float(row["collisions_diff"] / oracle["collisions_diff"]))
    return shares


@dataclass(frozen=True)
class Check:
    """One question of the study, decided on a selection seed and confirmed on another."""

    question: str
    choice: str
    selection: str
    confirmation: str
    verdict: str


def _describe(r: pd.Series) -> str:
    return (
        f"C {r.collisions:.4f}, minus none {r.collisions_diff:+.4f} "
        f"[{r.collisions_diff_lo:+.4f}, {r.collisions_diff_hi:+.4f}]; steps {r.steps:.2f}, "
        f"minus none {r.steps_diff:+.2f} [{r.steps_diff_lo:+.2f}, {r.steps_diff_hi:+.2f}]; "
        f"n {int(r.paired)}"
    )


def safe_and_faster(r: pd.Series) -> bool:
    """As safe as none (paired excess <= :data:`SAFE_EXCESS`) and faster (steps CI below 0)."""
    return bool(r.collisions_diff_hi <= SAFE_EXCESS and r.steps_diff_hi < 0.0)


def safer_halfway_close(r: pd.Series, oracle: pd.DataFrame) -> bool:
    """Safer than none (CI below 0), at or below the midpoint of none and the oracle of its
    seed (``oracle`` indexed by seed), and within :data:`STEPS_SLACK` steps of none."""
    if int(r.seed) not in oracle.index:
        return False
    c_none = r.collisions - r.collisions_diff
    mid = (c_none + float(oracle.loc[int(r.seed), "collisions"])) / 2
    return bool(r.collisions_diff_hi < 0.0 and r.collisions <= mid and r.steps_diff <= STEPS_SLACK)


def _confirm(
    out: pd.DataFrame, question: str, pick: pd.Series, seeds: list[int], ok: Callable[..., bool]
) -> Check:
    """The check of ``pick`` (chosen on ``seeds[0]``) on ``seeds[1]`` by the criterion ``ok``."""
    choice = f"{pick.estimator} ({pick.belief}), budget {pick.budget}"
    if len(seeds) < 2:
        return Check(question, choice, _describe(pick), "-", "selection only (one seed)")
    again = out[
        (out["seed"] == seeds[1])
        & (out["regime"] == pick.regime)
        & (out["size"] == pick["size"])
        & (out["estimator"] == pick.estimator)
        & (out["budget"] == pick.budget)
        & (out["belief"] == pick.belief)
    ]
    if again.empty:
        return Check(question, choice, _describe(pick), "not run", "selection only")
    r = again.iloc[0]
    verdict = "confirmed" if ok(r) else "not confirmed"
    return Check(question, choice, _describe(pick), _describe(r), verdict)


def checks(out: pd.DataFrame) -> list[Check]:
    """The study's two questions (module docstring), per size, where the data has their shape.

    Fixed sensing at r = 3: among the learned estimators, beliefs and budgets that are as safe as
    none and faster on the first seed, the fastest, confirmed on the second. Periodic k = 2 at
    budget 0.01: among the learned estimators and beliefs that are safer than none, at or below
    the midpoint to the oracle and within :data:`STEPS_SLACK` steps on the first seed, the one
    with the fewest collisions, confirmed on the second. Where none qualifies the closest is
    shown, "not met".
    """
    if out.empty:
        return []
    found: list[Check] = []
    seeds = sorted({int(s) for s in out["seed"]})
    learned = out[out["estimator"].isin(LEARNED) & out["collisions_diff"].notna()]
    first = learned[learned["seed"] == seeds[0]]
    for size in sorted({int(s) for s in first["size"]}):
        here = first[first["size"] == size]
        fixed = here[(here["regime"] == "fixed, r=3") & (here["budget"] != "eq. 9")]
        if not fixed.empty:
            question = f"fixed r=3, L={size}: as safe as none and faster, at a budget"
            good = fixed[[safe_and_faster(r) for _, r in fixed.iterrows()]]
            if good.empty:
                best = fixed.sort_values(["collisions_diff_hi", "steps_diff"]).iloc[0]
                found.append(Check(question, "none qualifies", _describe(best), "-", "not met"))
            else:
                best = good.sort_values("steps_diff").iloc[0]
                found.append(_confirm(out, question, best, seeds, safe_and_faster))
        periodic = here[(here["regime"] == "periodic k=2, r=3") & (here["budget"] == "0.01")]
        if not periodic.empty:
            oracle = out[
                (out["estimator"] == "oracle")
                & (out["regime"] == "periodic k=2, r=3")
                & (out["size"] == size)
                & (out["budget"] == "0.01")
                & (out["belief"] == "distribution")
            ].set_index("seed")
            ok = partial(safer_halfway_close, oracle=oracle)
            question = (
                f"periodic k=2, L={size}, budget 0.01: safer than none, at or below the midpoint "
                f"to the oracle, within {STEPS_SLACK} steps"
            )
            good = periodic[[ok(r) for _, r in periodic.iterrows()]]
            if good.empty:
                best = periodic.sort_values("collisions").iloc[0]
                choice = f"none qualifies; fewest collisions: {best.estimator} ({best.belief})"
                found.append(Check(question, choice, _describe(best), "-", "not met"))
            else:
                best = good.sort_values("collisions").iloc[0]
                found.append(_confirm(out, question, best, seeds, ok))
    return found


def write(out: pd.DataFrame, out_dir: Path, write_text: object) -> None:
    """``awareness.csv`` and ``awareness.png`` into ``out_dir`` (``write_text(path, text)``)."""
    buf = io.StringIO()
    out.to_csv(buf, index=False, float_format="%.6g")
    write_text(out_dir / "awareness.csv", buf.getvalue())  # type: ignore[operator]
    figure(out, out_dir / "awareness.png")


@drawer.background
def figure(out: pd.DataFrame, path: Path) -> None:
    """Collisions against steps per regime (rows) and size (columns), 95% CIs as bars."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from sabench.io import atomic_write_bytes

    regimes = sorted(set(out["regime"]))
    sizes = sorted({int(s) for s in out["size"]})
    fig, axes = plt.subplots(
        len(regimes),
        len(sizes),
        figsize=(max(8.4, 4.2 * len(sizes)), 3.2 * len(regimes) + 0.8),
        squeeze=False,
    )
    colors = {"none": "k", "kalman": "C0", "gru": "C1", "goal": "C2", "oracle": "C3"}
    # An end-to-end policy (a controller other than game, estimator none): a colour of its own.
    others = sorted({str(c) for c in out["controller"] if c != "game"})
    colors |= {c: f"C{4 + i}" for i, c in enumerate(others)}
    markers = {"eq. 9": "o", "0.05": "s", "0.01": "^", NO_BUDGET: "D"}
    seed0 = out[out["seed"] == out["seed"].min()]
    for i, regime in enumerate(regimes):
        for j, size in enumerate(sizes):
            ax = axes[i][j]
            cell = seed0[(seed0["regime"] == regime) & (seed0["size"] == size)]
            _points(ax, cell, colors, markers)
            ax.set_title(f"{regime}, L={size}", fontsize=9)
            ax.set_xlabel("steps per episode")
            ax.set_ylabel("agent collisions per episode")
            ax.grid(alpha=0.3)
    handles = [
        plt.Line2D([], [], color=c, marker="o", ls="", label=n) for n, c in colors.items()
    ] + [
        plt.Line2D([], [], color="gray", marker=m, ls="", label=f"budget {b}")
        for b, m in markers.items()
        if b != NO_BUDGET
    ]
    handles.append(plt.Line2D([], [], color="gray", marker="o", mfc="white", ls="", label="region"))
    fig.legend(handles=handles, loc="upper center", ncol=5, fontsize=8, frameon=False)
    fig.tight_layout(rect=(0, 0, 1, 1 - 0.8 / (3.2 * len(regimes) + 0.8)))
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100, metadata={"Software": None})
    plt.close(fig)
    atomic_write_bytes(path, buf.getvalue())


def _points(
    ax: object, cell: pd.DataFrame, colors: dict[str, str], markers: dict[str, str]
) -> None:
    """Each row's point with its two CIs as bars (``errorbar(capsize=2, lw=0.8)``), the bars of
    all rows as one collection and their caps as two scatters, the points after them."""
    from matplotlib.collections import LineCollection

    if cell.empty:
        return
    x, y = cell["steps"].to_numpy(float), cell["collisions"].to_numpy(float)
    xlo, xhi = cell["steps_lo"].to_numpy(float), cell["steps_hi"].to_numpy(float)
    ylo, yhi = cell["collisions_lo"].to_numpy(float), cell["collisions_hi"].to_numpy(float)
    colour = [
        colors.get(str(e) if c == "game" else str(c), "C7")
        for c, e in zip(cell["controller"], cell["estimator"], strict=True)
    ]
    segments = [[(a, c), (b, c)] for a, b, c in zip(xlo, xhi, y, strict=True)]
    segments += [[(c, a), (c, b)] for a, b, c in zip(ylo, yhi, x, strict=True)]
    ax.add_collection(LineCollection(segments, colors=colour * 2, linewidths=0.8, zorder=2))  # type: ignore[attr-defined]
    caps = {
        "|": (np.concatenate([xlo, xhi]), np.concatenate([y, y])),
        "_": (np.concatenate([x, x]), np.concatenate([ylo, yhi])),
    }
    for marker, (cx, cy) in caps.items():
        ax.scatter(cx, cy, marker=marker, s=16, c=colour * 2, linewidths=1.0, zorder=2)  # type: ignore[attr-defined]
    points: dict[tuple[str, str, str], list[tuple[float, float]]] = {}
    for c, budget, belief, px, py in zip(colour, cell["budget"], cell["belief"], x, y, strict=True):
        face = "white" if belief == "region" else c
        points.setdefault((markers.get(str(budget), "D"), c, face), []).append((px, py))
    for (marker, c, face), xy in points.items():
        px, py = zip(*xy, strict=True)
        ax.plot(px, py, marker, color=c, mfc=face, ms=6, ls="none")  # type: ignore[attr-defined]


def markdown(out: pd.DataFrame) -> str:
    """The study's section: the checks, then the table per regime (selection seed)."""
    text = io.StringIO()
    text.write("## The value of awareness (paired episodes, each estimator minus none)\n\n")
    text.write(
        "Agent collisions and steps per episode, each estimator minus `estimator=none` under "
        "the same regime, size, budget and seed on the very same episodes: mean [95% bootstrap "
        "CI]. `oracle share`: the share of the oracle's benefit the estimator earns (empty "
        "where the oracle's own benefit has a CI that includes 0). A controller other than "
        "`game` with `estimator=none` and budget `-` is an end-to-end policy with no "
        "estimator (`recurrent_ppo`: an LSTM policy on the o-agent's own observations); its "
        "`minus none` is from `game` with `estimator=none` and no budget (eq. 9; on a seed "
        "without it, the loosest budget run) on the same episodes.\n\n"
    )
    found = checks(out)
    if found:
        text.write(
            markdown_table(
                ["question", "choice", "selection seed", "confirmation seed", "verdict"],
                [[c.question, c.choice, c.selection, c.confirmation, c.verdict] for c in found],
            )
        )
        text.write("\n")
    seed0 = out[out["seed"] == out["seed"].min()]
    rows = []
    for _, r in seed0.iterrows():
        diff = (
            "-"
            if pd.isna(r.get("collisions_diff"))
            else f"{r.collisions_diff:+.4f} [{r.collisions_diff_lo:+.4f}, "
            f"{r.collisions_diff_hi:+.4f}]"
        )
        steps = "-" if pd.isna(r.get("steps_diff")) else f"{r.steps_diff:+.2f}"
        share = "" if pd.isna(r.oracle_share) else f"{r.oracle_share:.2f}"
        rows.append(
            [
                r.regime,
                int(r["size"]),
                r.controller,
                r.estimator,
                r.budget,
                r.belief,
                int(r.episodes),
                f"{r.collisions:.4f}",
                diff,
                f"{r.steps:.2f}",
                steps,
                share,
            ]
        )
    text.write(
        markdown_table(
            [
                "regime",
                "size",
                "controller",
                "estimator",
                "budget",
                "belief",
                "episodes",
                "collisions",
                "minus none",
                "steps",
                "minus none",
                "oracle share",
            ],
            rows,
        )
    )
    text.write(
        "\nEvery cell (every seed, with CIs of the means) is in `awareness.csv`; "
        "`awareness.png` plots collisions against steps.\n\n"
    )
    return text.getvalue()
