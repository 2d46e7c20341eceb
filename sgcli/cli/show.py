"""``sgcli show``: the picture of one scored episode (candidates, choice, heatmap, supports, grasps)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer

from sgcli.cli._console import console
from sgcli.cli.options import (
    DEFAULT_CACHE,
    CacheOpt,
    CameraOpt,
    DatasetArg,
    DebugOpt,
    DeviceOpt,
    EmbedderOpt,
    GraspAssignmentOpt,
    QuietOpt,
    RootOpt,
    SegmentatorOpt,
    SplitFileOpt,
    SupportModeOpt,
)
from sgcli.datasets.base import IMAGE_FILES
from sgcli.datasets.imageio import check_image_suffix
from sgcli.datasets.registry import open_dataset, resolve_root
from sgcli.errors import ConfigError, SgcliError
from sgcli.report import episode_details, episode_row, save_image
from sgcli.store.atomic import check_writable
from sgcli.store.candidates import open_candidates
from sgcli.store.episodes import check_episodes_request, check_episodes_sources, read_episodes
from sgcli.store.layout import CacheLayout, EpisodesKey, RunLayout


def _evaluated_row(run: RunLayout, key: EpisodesKey, results: Path | None, i: int, row: dict) -> dict | None:
    """Row ``i`` of the newest per-episode file ``evaluate`` wrote for this episodes file, if any."""
    found = run.evaluated_rows(key, results)
    with_heads = [f for f in found if f[0].heads is not None]  # those hold the grasps
    if not found:
        return None
    path = (with_heads or found)[0][1]
    try:
        lines = path.read_text().splitlines()
        found = json.loads(lines[i]) if i < len(lines) else None
    except (OSError, ValueError):
        raise SgcliError(
            f"{path}: not a readable per-episode file; rerun `sgcli evaluate` or pass another --results"
        ) from None
    if not found or found.get("query") != row["query"] or found.get("class_id") != row["class_id"]:
        return None  # evaluated on other episodes: ignore it
    return found


def show(
    dataset: DatasetArg,
    split: Annotated[str, typer.Option(help="Split of the episodes file.")],
    fold: Annotated[int | None, typer.Option(help="Fold of a folded split (10i: 0..3).")] = None,
    shots: Annotated[int, typer.Option(help="Shots of the episodes file.")] = 1,
    seed: Annotated[int, typer.Option(help="Seed of the episodes file.")] = 0,
    episode: Annotated[int, typer.Option(help="Index of the episode in the file (0-based, as in the report).")] = 0,
    out: Annotated[Path, typer.Option(help="Picture to write (.png or .jpg).")] = Path(
        "episode.png"
    ),
    heads: Annotated[Path | None, typer.Option( help="Heads checkpoint: predict the grasp (else the grasp `evaluate` stored, if any)." ),] = None,
    results: Annotated[Path | None, typer.Option( help="Results folder of `sgcli evaluate` to take the grasp from (default: in the cache).", show_default=False, ),] = None,
    segmentator: SegmentatorOpt = "classic",
    embedder: EmbedderOpt = "handcrafted",
    support_mode: SupportModeOpt = None,
    finetune_steps: Annotated[int, typer.Option(help="Show the episodes `score --finetune-steps N` wrote.")] = 0,
    scale: Annotated[float | None, typer.Option( help="Frame-to-picture scale (default: small frames enlarged to 640 px).", show_default=False, ),] = None,
    root: RootOpt = None,
    camera: CameraOpt = "kinect",
    split_file: SplitFileOpt = None,
    grasp_assignment: GraspAssignmentOpt = None,
    cache: CacheOpt = DEFAULT_CACHE,
    device: DeviceOpt = "cpu",
    quiet: QuietOpt = False,
    debug: DebugOpt = False,
) -> None:
    """Draw one episode: the query's candidates and the chosen one, its heatmap, the supports and the grasps."""
    if scale is not None and not 0 < scale <= 8:
        raise ConfigError(f"--scale {scale}: choose a value in (0, 8]")
    check_image_suffix(out, "--out")
    check_writable(out, "--out")
    reader = open_dataset(
        dataset, resolve_root(dataset, root), camera=camera, split_file=split_file, grasp_assignment=grasp_assignment
    )
    paths = CacheLayout.of(cache, reader).run(segmentator, embedder)
    mode = support_mode or reader.episode_protocol(split).support_mode
    key = EpisodesKey(split, fold, shots, seed, mode, finetune_steps)
    episodes_file = paths.episodes(key)
    scored = read_episodes(episodes_file)
    if scored.attrs.get("dataset") not in (None, reader.name):
        raise SgcliError(
            f"{episodes_file}: episodes of {scored.attrs.get('dataset')!r}, not {reader.name}; pass the right --cache"
        )
    check_episodes_request(episodes_file, scored, key, reader.split_definition(split, fold))
    n = len(scored.episodes)
    if not 0 <= episode < n:
        hint = "it has no episode; rerun `sgcli score` with -n" if n == 0 else f"choose 0..{n - 1}"
        raise ConfigError(
            f"--episode {episode}: {episodes_file} has {n} episode{'s' if n != 1 else ''}; {hint}"
        )
    row = episode_row(scored, episode)
    if heads is None:
        evaluated = _evaluated_row(paths, key, results, episode, row)
        if evaluated is not None:
            row.update({k: evaluated[k] for k in ("grasp", "a_sem", "a_sem_gr") if k in evaluated})
    # The caches' fingerprints, as evaluate checks them: a query frame whose files changed since
    # `propose`, or episodes scored from other candidates, would draw another scene's masks.
    with open_candidates(paths.candidates, reader.sources(IMAGE_FILES), [row["query"]]) as candidates:
        check_episodes_sources(episodes_file, scored, candidates.table)
        details = episode_details(reader, paths, row, heads, device, candidates=candidates, seed=seed)
    path = save_image(out, details.figure(scale, seed))
    image_h, image_w = details.frame.height, details.frame.width
    console.print(
        f"wrote {path} (episode {episode} of {n} in {episodes_file.name}, frame {image_w}x{image_h})"
    )
    console.print(details.summary(), highlight=False, soft_wrap=True)
