"""Where the score goes: each track's 1000 - score split into the tiles missed and the frames spent.

The game pays 1000/N for each of a track's N road tiles driven and charges 0.1 a frame, the zoom
frames included, so on every track, to the record's rounding of the score,

    1000 - score = 1000 * (N - tiles_visited) / N + 0.1 * (zoom_frames + steps).

An episode ends early only once the lap is driven, so a track with a tile missed runs the clock
to the time limit. The tile part splits by where the missed tiles lie, corner or straight
(:func:`corner_mask`), where the record lists them (``missed_tiles``, recorded since 2026-12-20;
older records: "where not recorded", never guessed); the frame part by how the frames went: all
four wheels on the grass, on the road heading more than 90 degrees against the track (the wrong
way: tiles already driven, which pay nothing), and the other frames (the zoom frames among them).
:func:`levers` estimates what each way out is worth, paired with the expert on the same track.
Pure functions over compact trials (:mod:`worldplan.evaluation.records`), then the report's table
and figure; the tracks' corners and the expert's drive come from
:mod:`worldplan.evaluation.expert_tracks`.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from worldplan.env.car_racing import heading_change
from worldplan.evaluation.records import RecordError, spread
from worldplan.files import write_atomic, write_json_atomic
from worldplan.training.figures import save_figure

TILE_PARTS = ("tiles_corner", "tiles_straight", "tiles_unplaced")
FRAME_PARTS = ("frames_grass", "frames_wrong_way", "frames_other")
PARTS = (*TILE_PARTS, *FRAME_PARTS, "unexplained")
PART_LABELS = {"tiles_corner": "tiles missed on corners", "tiles_straight": "tiles missed on straights",
               "tiles_unplaced": "tiles missed, where not recorded", "frames_grass": "frames on the grass",
               "frames_wrong_way": "frames driven the wrong way", "frames_other": "other frames (zoom included)",
               "unexplained": "unexplained (the record's rounding)"}
PART_COLOURS = {"tiles_corner": "tab:red", "tiles_straight": "tab:orange", "tiles_unplaced": "tab:brown",
                "frames_grass": "tab:green", "frames_wrong_way": "tab:purple", "frames_other": "#c8c8c8"}
LEVERS = ("tiles", "wrong_way", "grass", "pace", "expert")
LEVER_LABELS = {"tiles": "every missed tile driven, in the same frames (the ceiling)",
                "wrong_way": "its wrong-way steps driven forward at its own pace",
                "grass": "its steps on the grass driven forward at its own pace",
                "pace": "its forward steps at the expert's pace on the track",
                "expert": "the expert's drive of the track (the whole gap)"}
CAUSES = ("wrong_way", "grass", "pace")  # the levers compared for "worth most"; "tiles" is their ceiling
CAUSE_NAMES = {"wrong_way": "no wrong way", "grass": "no grass", "pace": "the expert's pace"}
NEEDED = ("seed", "score", "tiles_visited", "track_tiles", "steps", "grass_steps", "backwards_steps")
FRAME_COST, FULL_SCORE = 0.1, 1000.0


def corner_rule(turn: float, span: int) -> str:
    """The corner rule in words, for the report."""
    return (f"a tile is a corner tile when the road's heading changes by more than {turn} rad over the {span} "
            f"tiles centred on it (env.corner_turn, env.corner_span; car_racing.heading_change)")


def corner_mask(headings: np.ndarray, turn: float, span: int) -> np.ndarray:
    """(N,) bool from the (N,) road headings (radians) of a track: tile i is a corner tile when
    the heading changes by more than ``turn`` from tile i - span//2 to tile i + span - span//2
    (:func:`~worldplan.env.car_racing.heading_change` over ``span`` tiles, centred on tile i)."""
    return np.roll(heading_change(np.asarray(headings, dtype=float), span), span // 2) > turn


def check_trial(trial: dict, source: str) -> None:
    """Raise a :class:`RecordError` naming ``source`` where a trial lacks what the split reads
    (:data:`NEEDED`), or lists missed tiles that do not match its count of tiles."""
    lacking = [key for key in NEEDED if not isinstance(trial.get(key), (int, float))]
    if lacking:
        raise RecordError(f"{source}: track seed {trial.get('seed')} lacks {', '.join(lacking)} (a record from "
                          f"before the benchmark recorded how the car drove)")
    missed = trial.get("missed_tiles")
    if missed is not None and len(set(missed)) != trial["track_tiles"] - trial["tiles_visited"]:
        raise RecordError(f"{source}: track seed {trial['seed']} lists {len(set(missed))} missed tiles, but drove "
                          f"{trial['tiles_visited']} of {trial['track_tiles']}")


def tile_parts(trial: dict, corners: np.ndarray | None) -> dict[str, float]:
    """{:data:`TILE_PARTS`: points} of one track: 1000/N a missed tile, placed on a corner or a
    straight by ``corners`` ((N,) bool, :func:`corner_mask`) where the trial lists its missed
    tiles, else all "where not recorded"."""
    n, missed = trial["track_tiles"], trial.get("missed_tiles")
    per_tile = FULL_SCORE / n
    parts = dict.fromkeys(TILE_PARTS, 0.0)
    if missed is None:
        parts["tiles_unplaced"] = per_tile * (n - trial["tiles_visited"])
        return parts
    if corners is None or len(corners) != n:
        raise RecordError(f"track seed {trial['seed']}: the regenerated track has "
                          f"{None if corners is None else len(corners)} tiles, the record {n}")
    on_corner = int(np.count_nonzero(corners[np.asarray(sorted(set(missed)), dtype=int)])) if missed else 0
    parts["tiles_corner"] = per_tile * on_corner
    parts["tiles_straight"] = per_tile * (len(set(missed)) - on_corner)
    return parts


def frame_parts(trial: dict, zoom_frames: int) -> dict[str, float]:
    """{:data:`FRAME_PARTS`: points} of one track: 0.1 a frame, on the grass (all four wheels),
    the wrong way (on the road, heading against the track) and the rest (the zoom frames among
    them); the meter counts the grass and the wrong way apart, so the three add up."""
    grass, wrong = trial["grass_steps"], trial["backwards_steps"]
    return {"frames_grass": FRAME_COST * grass, "frames_wrong_way": FRAME_COST * wrong,
            "frames_other": FRAME_COST * (zoom_frames + trial["steps"] - grass - wrong)}


def split_loss(trial: dict, zoom_frames: int, corners: np.ndarray | None = None) -> dict[str, float]:
    """{"loss": 1000 - score, each of :data:`PARTS`} of one track; the parts sum to the loss,
    "unexplained" being what the game's formula leaves (the record's rounding, < 0.001; anything
    else, e.g. the -100 for leaving the playfield, would show there)."""
    parts = tile_parts(trial, corners) | frame_parts(trial, zoom_frames)
    loss = FULL_SCORE - trial["score"]
    return {"loss": loss} | parts | {"unexplained": loss - sum(parts.values())}


def forward_steps(trial: dict) -> int:
    """The steps on the road heading along the track (neither on the grass nor the wrong way)."""
    return trial["steps"] - trial["grass_steps"] - trial["backwards_steps"]


def forward_pace(trial: dict) -> float:
    """Tiles driven per forward step (:func:`forward_steps`); 0 where it drove none."""
    forward = forward_steps(trial)
    return trial["tiles_visited"] / forward if forward > 0 else 0.0


def levers(trial: dict, expert: dict | None = None) -> dict[str, float | None]:
    """What each way out is worth on one track, in points, each alone and at most the missed
    tiles' worth (:data:`LEVER_LABELS`): every missed tile driven; the wrong-way or grass steps
    spent driving forward at its own forward pace (:func:`forward_pace`); its forward steps at the
    ``expert``'s forward pace on the same track; the expert's score. Estimates: a step spent
    otherwise buys tiles at a pace, and a lap finished sooner would save frames these leave out.
    None where there is no expert trial."""
    n, missed = trial["track_tiles"], trial["track_tiles"] - trial["tiles_visited"]
    pace = forward_pace(trial)

    def worth(tiles: float) -> float:
        return FULL_SCORE / n * min(missed, max(0.0, tiles))

    out = {"tiles": FULL_SCORE / n * missed, "wrong_way": worth(trial["backwards_steps"] * pace),
           "grass": worth(trial["grass_steps"] * pace), "pace": None, "expert": None}
    if expert is not None:
        out["pace"] = worth(forward_steps(trial) * (forward_pace(expert) - pace))
        out["expert"] = expert["score"] - trial["score"]
    return out


def track_row(trial: dict, zoom_frames: int, corners: np.ndarray | None, expert: dict | None = None) -> dict:
    """One side of one track: seed, score, steps, tiles, :func:`split_loss` and :func:`levers`."""
    return ({key: trial[key] for key in ("seed", "score", "steps", "tiles_visited", "track_tiles")}
            | {"where_recorded": trial.get("missed_tiles") is not None}
            | split_loss(trial, zoom_frames, corners) | {"levers": levers(trial, expert)})


def largest_on(rows: list[dict]) -> dict[str, int] | None:
    """How many tracks each lever of :data:`CAUSES` is the largest on (None where one is not measured)."""
    if any(r["levers"][key] is None for r in rows for key in CAUSES):
        return None
    best = [max(CAUSES, key=lambda key, r=r: r["levers"][key]) for r in rows]
    return {key: best.count(key) for key in CAUSES}


def summarise(rows: list[dict]) -> dict:
    """Means over the tracks of one side: score, loss and each part; each lever's mean and its
    standard error and median (None where not measured) and the tracks each is the largest on
    (:func:`largest_on`); tracks that drove every tile; tracks whose missed tiles were recorded;
    the largest |unexplained|."""
    levers_known = {key: [r["levers"][key] for r in rows if r["levers"][key] is not None] for key in LEVERS}
    return {"tracks": len(rows), **{key: float(np.mean([r[key] for r in rows])) for key in ("score", "loss", *PARTS)},
            "levers": {key: spread(v) if v else None for key, v in levers_known.items()},
            "largest_on": largest_on(rows),
            "all_tiles": int(sum(r["tiles_visited"] == r["track_tiles"] for r in rows)),
            "where_recorded": int(sum(r["where_recorded"] for r in rows)),
            "max_unexplained": float(max(abs(r["unexplained"]) for r in rows))}


def worth_most(summary: dict) -> str:
    """The lever of :data:`CAUSES` with the largest mean worth."""
    known = {key: summary["levers"][key]["mean"] for key in CAUSES if summary["levers"][key] is not None}
    return max(known, key=known.get)


def account(run: dict, expert: dict, zoom_frames: int, corners: dict[int, np.ndarray]) -> dict:
    """``run`` (a compact record) beside ``expert`` (the expert's record) on the tracks both
    drove: per track each side's :func:`track_row`, each side's :func:`summarise` and the lever
    worth most. ``corners``: per seed the (N,) bool corner tiles, for the trials listing their
    missed tiles."""
    by_seed = {t["seed"]: t for t in expert["trials"]}
    pairs = [(t, by_seed[t["seed"]]) for t in run["trials"] if t["seed"] in by_seed]
    if not pairs:
        raise RecordError(f"{run['name']} and the expert's record share no track")
    for trial, expert_trial in pairs:
        check_trial(trial, run["name"])
        check_trial(expert_trial, expert["name"])
    tracks = [{"seed": t["seed"], "agent": track_row(t, zoom_frames, corners.get(t["seed"]), e),
               "expert": track_row(e, zoom_frames, corners.get(t["seed"]))} for t, e in pairs]
    agent_summary = summarise([t["agent"] for t in tracks])
    return {"agent": run["name"], "expert": expert["name"], "tracks": len(tracks), "zoom_frames": zoom_frames,
            "agent_summary": agent_summary, "expert_summary": summarise([t["expert"] for t in tracks]),
            "worth_most": worth_most(agent_summary), "per_track": tracks}


def _lever_cell(summary: dict, key: str) -> str:
    value = summary["levers"][key]
    return "-" if value is None else f"{value['mean']:+.1f} +- {value['se']:.1f} (median {value['median']:+.1f})"


def _part_cell(summary: dict, key: str) -> str | None:
    """A part's mean; None for corners and straights where no track listed its missed tiles."""
    placed = key in ("tiles_corner", "tiles_straight")
    return None if placed and summary["where_recorded"] == 0 else f"{summary[key]:.1f}"


def _part_row(label: str, key: str, a: dict, e: dict) -> str:
    cells = [_part_cell(a, key), _part_cell(e, key)]
    difference = "-" if None in cells else f"{a[key] - e[key]:+.1f}"
    return f"| {label} | {cells[0] or 'not recorded'} | {cells[1] or 'not recorded'} | {difference} |"


def table_lines(result: dict) -> list[str]:
    """Markdown lines: the mean parts of 1000 - score per side and their difference, then what
    each lever is worth (mean +- standard error over the tracks, and the median)."""
    a, e = result["agent_summary"], result["expert_summary"]
    return [f"| mean per track ({result['tracks']} tracks) | {result['agent']} | {result['expert']} | "
            f"{result['agent']} - {result['expert']} |", "| --- | ---: | ---: | ---: |",
            _part_row("score", "score", a, e), _part_row("**1000 - score**", "loss", a, e),
            *[_part_row(PART_LABELS[key], key, a, e) for key in PARTS if key != "unexplained"],
            f"| {PART_LABELS['unexplained']}, largest on a track | {a['max_unexplained']:.4f} | "
            f"{e['max_unexplained']:.4f} | |",
            f"| tracks with every tile driven | {a['all_tiles']} | {e['all_tiles']} | |",
            "| **worth, score points a track (each lever alone)** | | | |",
            *[f"| {LEVER_LABELS[key]} | {_lever_cell(a, key)} | {_lever_cell(e, key)} | |" for key in LEVERS]]


def describe(result: dict) -> str:
    """One line: the means and the lever worth most."""
    a, e = result["agent_summary"], result["expert_summary"]
    best = result["worth_most"]
    return (f"{result['agent']} on {result['tracks']} tracks: 1000 - score {a['loss']:.1f} (tiles "
            f"{sum(a[k] for k in TILE_PARTS):.1f}, frames {sum(a[k] for k in FRAME_PARTS):.1f}); expert "
            f"{e['loss']:.1f} (tiles {sum(e[k] for k in TILE_PARTS):.1f}, frames "
            f"{sum(e[k] for k in FRAME_PARTS):.1f}); worth most: {LEVER_LABELS[best]}, "
            f"{a['levers'][best]['mean']:+.1f} a track")


def plot_losses(result: dict, path: Path) -> Path:
    """One figure: per track, sorted by the agent's score, its loss parts as stacked bars and the
    expert's 1000 - score on the same track as a grey bar beside it."""
    tracks = sorted(result["per_track"], key=lambda t: t["agent"]["score"])
    x = np.arange(len(tracks))
    fig = Figure(figsize=(max(8.0, 0.11 * len(tracks) + 2), 4.2))
    ax = fig.add_subplot(1, 1, 1)
    bottom = np.zeros(len(tracks))
    for key in (*TILE_PARTS, *FRAME_PARTS):
        height = np.array([t["agent"][key] for t in tracks])
        if height.any():
            ax.bar(x - 0.2, height, 0.4, bottom=bottom, color=PART_COLOURS[key], label=PART_LABELS[key])
            bottom += height
    ax.bar(x + 0.2, [t["expert"]["loss"] for t in tracks], 0.4, color="#303030",
           label=f"{result['expert']}: 1000 - score")
    ax.set_xlim(-1, len(tracks))
    ax.set_xlabel(f"track, sorted by {result['agent']}'s score (lowest left)")
    ax.set_ylabel("1000 - score")
    ax.legend(fontsize=7, loc="upper right")
    fig.suptitle(describe(result).split("; worth")[0], fontsize=8)
    save_figure(fig, path)
    return path


def notes(result: dict) -> list[str]:
    """The lines under the table: :func:`describe`, the tracks each lever is largest on, the corner rule."""
    counts = result["agent_summary"]["largest_on"]
    lines = [describe(result) + "."]
    if counts:
        lines.append("The largest of the three on a track: " + ", ".join(
            f"{CAUSE_NAMES[key]} on {n}" for key, n in counts.items())
            + f" of {result['tracks']} tracks.")
    if result.get("corner_rule"):
        lines.append(f"Corners: {result['corner_rule']}.")
    return lines


def write_report(result: dict, out: Path) -> list[Path]:
    """OUT/losses.json (everything, per track), OUT/losses.md (the table), OUT/losses.png."""
    out.mkdir(parents=True, exist_ok=True)
    paths = [out / "losses.json", out / "losses.md", out / "losses.png"]
    write_json_atomic(paths[0], result, indent=1)
    write_atomic(paths[1], ("\n".join([*table_lines(result), "", *notes(result)]) + "\n").encode())
    plot_losses(result, paths[2])
    return paths
