"""report.csv, report.json and report.md from the results of :func:`cbil_taichi.report.run.run_report`."""

from __future__ import annotations

import csv
import io
import json
import math
from pathlib import Path

PAPER = {
    # Wu, Dou et al. 2024, Table "Normalized JS Divergence" (clip length 10 frames); columns clockwise,
    # counterclockwise, aggregation, alignment
    "latent_js": {"boids": (0.94, 0.91, 0.89, 0.96), "amp": (0.79, 0.69, 0.67, 0.79),
                  "cbil": (0.58, 0.52, 0.42, 0.37)},
    # Table "Normalized task return"
    "task_return": {"amp": ("0.76 +- 0.21", "0.72 +- 0.18", "0.85 +- 0.15", "0.82 +- 0.22"),
                    "cbil": ("0.78 +- 0.23", "0.92 +- 0.16", "0.96 +- 0.14", "0.93 +- 0.25")},
    # Table "influence of implicit state clustering": JS without / with
    "ablation_js": {"w/o": (0.65, 0.74, 0.56, 0.51), "w/": (0.58, 0.52, 0.42, 0.37)},
}
PAPER_ENTRIES = ("circling_cw", "circling_ccw", "aggregation", "alignment")
LABELS = {"real": "real fish, training block"}
"""Row labels of report.md where the method's name alone would not say what the row is."""
STAT_SHORT = {"polarisation": "polar.", "milling": "milling", "nearest_neighbour_distance": "NND",
              "speed": "speed", "turning_rate": "turning"}


def _text_file(path: Path, text: str) -> None:
    from ..atomic import atomic_path

    with atomic_path(path) as tmp:
        tmp.write_text(text)


def _cell(v, digits: int = 3) -> str:
    if v is None or v == "":
        return ""
    if isinstance(v, float):
        return "" if not math.isfinite(v) else f"{v:.{digits}f}"
    return str(v)


def write_csv(path: Path, rows: list[dict]) -> None:
    from .run import COLUMNS

    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(COLUMNS), extrasaction="ignore", lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({k: _cell(r.get(k), 6) for k in COLUMNS})
    _text_file(path, buf.getvalue())


def write_json(path: Path, result: dict) -> None:
    _text_file(path, json.dumps(result, indent=1, default=float) + "\n")


def _by(rows, entry, method):
    for r in rows:
        if r["entry"] == entry and r["method"] == method:
            return r
    return None


def _value(r, key, digits=3, std=None):
    if r is None:
        return ""
    if r.get("status") == "not trained":
        return "not trained"
    v = r.get(key)
    if v is None:
        return "n/a" if key.startswith("task_return") or key == "collisions_per_fish_minute" else "no reference"
    text = _cell(float(v), digits)
    if std and r.get(std) is not None:
        text += f" +- {_cell(float(r[std]), digits)}"
    return text


def _table(rows, entries, methods, key, digits=3, std=None) -> list[str]:
    names = [e.name for e in entries]
    out = ["| method | " + " | ".join(names) + " |", "|---|" + "---:|" * len(names)]
    for m in methods:
        if not any(_by(rows, n, m) for n in names):
            continue
        out.append(f"| {LABELS.get(m, m)} | " + " | ".join(_value(_by(rows, n, m), key, digits, std) for n in names)
                   + " |")
    return out


def _checks(rows, entry) -> list[str]:
    """The ranking checks for one entry (the paper's claims), each held / not held / cannot say."""
    def v(m, k="latent_js"):  # to the digits the tables show: a difference they hide is a tie
        r = _by(rows, entry, m)
        return None if r is None or r.get(k) is None else round(float(r[k]), 3)

    out = []
    c, a, b, t = v("cbil"), v("amp"), v("boids"), v("task")
    if None in (c, a, b):
        out.append("JS(cbil) < JS(amp) < JS(boids): cannot say (" + ", ".join(
            m for m, x in (("cbil", c), ("amp", a), ("boids", b)) if x is None) + " missing)")
    else:
        out.append(f"JS(cbil) < JS(amp) < JS(boids): {'holds' if c < a < b else 'does not hold'} "
                   f"({c:.3f}, {a:.3f}, {b:.3f})")
    if None in (c, t):
        out.append("JS(cbil) < JS(task): cannot say")
    else:
        out.append(f"JS(cbil) < JS(task): {'holds' if c < t else 'does not hold'} ({c:.3f}, {t:.3f})")
    rc, rt = v("cbil", "task_return"), v("task", "task_return")
    if None not in (rc, rt) and rt > 0:
        out.append(f"task return(cbil) >= 0.9 task return(task): {'holds' if rc >= 0.9 * rt else 'does not hold'} "
                   f"({rc:.3f}, {rt:.3f})")
    rb, rcb = _by(rows, entry, "boids"), _by(rows, entry, "cbil")
    from .run import STATS

    if rb and rcb and all(rb.get(f"js_{k}") is not None and rcb.get(f"js_{k}") is not None for k in STATS):
        wins = sum(round(float(rcb[f"js_{k}"]), 3) < round(float(rb[f"js_{k}"]), 3) for k in STATS)
        out.append(f"collective statistics closer than Boids' on at least 4 of 5: "
                   f"{'holds' if wins >= 4 else 'does not hold'} ({wins} of 5)")
    real = v("real")
    if real is not None:
        out.append(f"the recording's own training block scores {real:.3f} against the same held-out block")
    return out


def _held_out_section(rows, result, held_out) -> list[str]:
    """The held-out entries: one table each (report/held_out.py) and the checks of the long-reference bar."""
    from .held_out import RULE_ROWS
    from .run import LEARNED, REAL, STATS

    if not held_out:
        return []
    keys = [f"js_{k}" for k in STATS] + ["js_wall_distance"]
    out = ["## Held-out recordings: minutes of real fish on their scene's test split", "",
           "Measured as `cbil compare` measures a scene (report/held_out.py): 6 distribution statistics (JS; "
           "walls: distance to the nearest side wall), their mean with its 90 % block-bootstrap interval, the "
           "latent JS under this report's MVAE, and in a ring the collective reversals per minute and the "
           "one-way fraction. `tuned`: the rule's parameters chosen on the validation split. The last row is "
           "the floor below which a row cannot be told from real fish.", ""]
    methods = list(LEARNED) + list(RULE_ROWS) + [REAL]
    for spec in held_out:
        summary = result.get("held_out", {}).get(spec.name)
        if summary is None:
            out += [f"**{spec.name}** ({spec.behaviour}): skipped: {result['skipped'].get(spec.name, '')}.", ""]
            continue
        ring = any(r.get("reversal_rate") is not None for r in rows if r["entry"] == spec.name)
        out += [f"**{spec.name}**: {spec.behaviour}; scene {summary['scene']}, {summary['split']} split: "
                f"{', '.join(summary['files'])} ({summary['pieces']} pieces, {summary['minutes']:.1f} min).", "",
                "| method | prior | " + " | ".join(STAT_SHORT.get(k[3:], "walls") for k in keys)
                + " | mean of 6 [90 %] | latent JS |" + (" reversals / min | one-way |" if ring else ""),
                "|---|---|" + "---:|" * (len(keys) + 2 + 2 * ring)]
        for m in methods:
            r = _by(rows, spec.name, m)
            if r is None:
                continue
            label = m if m != REAL else ("real fish, each file against the others" if len(summary["files"]) > 1
                                         else "real fish, first half against second")
            mean = _value(r, "js_mean6")
            if r.get("js_mean6_low") is not None:
                mean += f" [{r['js_mean6_low']:.3f}, {r['js_mean6_high']:.3f}]"
            cells = [label, r.get("prior", ""), *(_value(r, k) for k in keys), mean, _value(r, "latent_js")]
            if ring:
                cells += [_value(r, "reversal_rate", 2), _value(r, "one_way_fraction", 2)]
            out.append("| " + " | ".join(cells) + " |")
        out += ["", "- " + "; ".join(_held_out_checks(rows, spec.name, ring)), ""]
    return out


def _held_out_checks(rows, entry, ring: bool) -> list[str]:
    from .held_out import RULE_ROWS

    c = _by(rows, entry, "cbil")
    if c is None or c.get("js_mean6") is None:
        return ["cbil: not trained, nothing to check"]
    rules = [r for r in (_by(rows, entry, m) for m in RULE_ROWS if m != "zeros") if r and r.get("js_mean6") is not None]
    best = min(rules, key=lambda r: r["js_mean6"])
    below = c["js_mean6"] < best["js_mean6"]
    beyond = "; beyond the intervals" if c["js_mean6_high"] < best["js_mean6_low"] else "; not beyond the intervals"
    out = [f"mean of 6, cbil below every rule: {'holds' if below else 'does not hold'} "
           f"({c['js_mean6']:.3f} against {best['method']}'s {best['js_mean6']:.3f}{beyond if below else ''})"]
    if c.get("latent_js") is not None:
        lat = min(rules, key=lambda r: r.get("latent_js", math.inf))
        out.append(f"latent JS, cbil below every rule: {'holds' if c['latent_js'] < lat['latent_js'] else 'does not hold'}"
                   f" ({c['latent_js']:.3f} against {lat['method']}'s {lat['latent_js']:.3f})")
    b = _by(rows, entry, "boids")
    if b is not None:
        keys = [k for k in c if k.startswith("js_") and k not in ("js_mean5", "js_mean6", "js_mean6_low", "js_mean6_high")]
        wins = sum(round(c[k], 3) < round(b[k], 3) for k in keys)
        out.append(f"closer than Boids on at least 4 of 6 statistics: {'holds' if wins >= 4 else 'does not hold'} "
                   f"({wins} of 6)")
    real = _by(rows, entry, "real")
    if ring and real is not None and real.get("reversal_rate") and c.get("reversal_rate") is not None:
        ratio = c["reversal_rate"] / real["reversal_rate"]
        diff = c["one_way_fraction"] - real["one_way_fraction"]
        out.append(f"reversal rate within a factor of 2 of the fish's: {'holds' if 0.5 <= ratio <= 2 else 'does not hold'}"
                   f" ({c['reversal_rate']:.2f} against {real['reversal_rate']:.2f} / min)")
        out.append(f"one-way fraction within 0.15 of the fish's: {'holds' if abs(diff) <= 0.15 else 'does not hold'} "
                   f"({c['one_way_fraction']:.2f} against {real['one_way_fraction']:.2f})")
    return out


def write_markdown(path: Path, result: dict, entries, held_out=()) -> None:
    from .run import LEARNED, METHODS, NOCLUST, REAL, STATS

    rows = result["rows"]
    methods = list(METHODS) + [NOCLUST, REAL]
    simulated = methods[:-1]  # APD and task return are of controllers, not of the recording
    s = result["settings"]
    lines = ["# cbil report", "",
             f"Command: `{result.get('command', 'cbil report')}`; wall time {result.get('wall_s', 0):.0f} s. "
             "Definitions, the references and how to read these numbers: docs/report.md. Lower is closer for "
             "every JS divergence and Frechet distance; higher APD is more diverse.", "",
             f"Settings: {s['episodes']} schools x {s['seconds']:g} s per method after {s['settle_s']:g} s "
             f"(scene fish count{', at most ' + str(s['max_fish']) if s['max_fish'] else ''}); APD "
             f"{s['apd_trajectories']} trajectories x {s['apd_frames']} frames from each of {s['apd_states']} "
             f"initial states, action noise {s['apd_noise']:g}; task return {s['eval_episodes']} episodes x "
             f"{s['eval_fish']} fish x {s['eval_seconds']:g} s; seed {s['seed']}.", ""]
    if held_out:
        read = "all of it" if s.get("held_out_reference_s") is None else f"the first {s['held_out_reference_s']:g} s"
        lines += [f"Held-out recordings: {s['held_out_schools']} schools x {s['held_out_seconds']:g} s per "
                        f"controller; of each piece of the recording, {read}; {s['held_out_bootstrap']} bootstrap "
                        "draws.", ""]
    if entries:
        lines += ["## References", "", "| entry | task | recording | frames | training block | held-out block | scene | "
                  "held-out clips (with symmetric copies) | rotation about the tank centre |", "|---|---|---|---|---|---|---|---:|---:|"]
        for e in entries:
            r = result["references"].get(e.name)
            if r is None:
                lines.append(f"| {e.name} | {e.task} | {e.recording} | {e.frames[0]}-{e.frames[1]} | | | {e.scene} | "
                             f"skipped | |")
                continue
            lines.append(f"| {e.name} | {e.task}{' ' + e.direction if e.direction else ''} | {e.recording} | "
                         f"{e.frames[0]}-{e.frames[1]} | {r['train_frames'][0]}-{r['train_frames'][1]} | "
                         f"{r['held_out_frames'][0]}-{r['held_out_frames'][1]} | {e.scene} | {r['held_out_clips']} "
                         f"({r['symmetric_copies']}) | {r['rotation']:+.3f} |")
        for name, why in result["skipped"].items():
            lines.append(f"\nSkipped {name}: {why}.")
        lines += ["", "## Main table: JS divergence of MVAE latents to the held-out reference", "",
                  "+- the leave-one-school-out jackknife's standard error (where there are 3 schools or more). The last "
                  "row is the recording's own training block against its held-out block: the floor of the column.", ""]
        lines += _table(rows, entries, methods, "latent_js", 3, "latent_js_std")
        if held_out:
            lines += ["", "The held-out recordings' latent JS is in their own section below, beside the rule controllers "
                      "tuned for their scenes."]
        paper_cols = [e.name for e in entries if e.name in PAPER_ENTRIES]
        if paper_cols:
            lines += ["", "The paper's published values (Wu, Dou et al. 2024, Table 'Normalized JS Divergence'; their "
                      "data and feature extractor, so only the ranking compares):", "",
                      "| method | " + " | ".join(paper_cols) + " |", "|---|" + "---:|" * len(paper_cols)]
            for m, vals in PAPER["latent_js"].items():
                lines.append(f"| {m} (paper) | " + " | ".join(f"{vals[PAPER_ENTRIES.index(c)]:.2f}" for c in paper_cols)
                             + " |")
        lines += ["", "## Frechet distance on MVAE features (not the paper's FID scale)", ""]
        lines += _table(rows, entries, methods, "frechet", 2)
        lines += ["", "## APD (positions in body lengths; mean +- std over initial states)", ""]
        lines += _table(rows, entries, simulated, "apd", 2, "apd_std")
        lines += ["", "## Normalised task return (mean +- std over episodes)", ""]
        lines += _table(rows, entries, simulated, "task_return", 3, "task_return_std")
        lines += ["", "Collisions per fish-minute:", ""]
        lines += _table(rows, entries, simulated, "collisions_per_fish_minute", 2)
        lines += ["", "## Collective statistics: JS divergence to the held-out tracks", ""]
        for e in entries:
            if e.name not in result["references"]:
                continue
            lines += [f"**{e.name}**", "", "| method | " + " | ".join(STAT_SHORT[k] for k in STATS) + " | mean of 5 |",
                      "|---|" + "---:|" * (len(STATS) + 1)]
            for m in methods:
                r = _by(rows, e.name, m)
                if r is None:
                    continue
                lines.append(f"| {LABELS.get(m, m)} | " + " | ".join(_value(r, f"js_{k}") for k in STATS)
                             + f" | {_value(r, 'js_mean5')} |")
            lines.append("")
    lines += _held_out_section(rows, result, held_out)
    if entries:
        lines += ["## Ablation: implicit-state clustering", "",
                  "| entry | without clustering (prior) | JS w/o | JS w/ | Frechet w/o | Frechet w/ | return w/o | return w/ |",
                  "|---|---|---:|---:|---:|---:|---:|---:|"]
        for e in entries:
            src = result["ablation_source"].get(e.name, "not trained")
            without = _by(rows, e.name, NOCLUST) or (_by(rows, e.name, "amp") if "amp" in src else None)
            with_ = _by(rows, e.name, "cbil")
            lines.append(f"| {e.name} | {src} | {_value(without, 'latent_js') or 'not trained'} | "
                         f"{_value(with_, 'latent_js')} | {_value(without, 'frechet', 2) or 'not trained'} | "
                         f"{_value(with_, 'frechet', 2)} | {_value(without, 'task_return') or 'not trained'} | "
                         f"{_value(with_, 'task_return')} |")
        lines += ["", "## Does the paper's ranking hold? Per entry", ""]
        for e in entries:
            lines.append(f"- **{e.name}**: " + "; ".join(_checks(rows, e.name)))
        lines += ["", "## Training curves and figures", ""]
        for stem, srcs in result["curves"].items():
            lines.append(f"- {stem}: " + ", ".join(f"{m}: {srcs.get(m, 'none')}" for m in LEARNED))
        lines.append("")
        lines += [f"- `{f}`" for f in result["figures"]] or ["- no figure (no reference data and no training data)"]
    _text_file(path, "\n".join(lines) + "\n")
