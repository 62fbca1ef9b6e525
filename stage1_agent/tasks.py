"""Where Stage I tasks come from: the sim task suite, or a JSONL/YAML list of photo tasks; plus sharding."""

from __future__ import annotations

from dataclasses import replace
import json
from pathlib import Path

import numpy as np

from actionnav.envs.embodiments import get_embodiment
from actionnav.envs.rehearsal import render_route
from actionnav.envs.sim import NavSim
from actionnav.envs.tasks import SPLITS, SUITES, NavTask, make_task_suite, make_task_variants
from stage1_agent.records import EMBODIMENTS, InputError, Task


MIN_IMAGE_SIDE = 32  # pixels: a smaller "photo" holds no route to imagine
VARIANT_START = 5_000  # seed-stream offset of extra tasks (`sim_variants`): clear of the suites and of build_sim's variants


def read_image(path: str | Path) -> np.ndarray:
    """(H, W, 3) uint8 RGB of an image file, or an `InputError` that says whether it is missing, not an image,
    truncated or too small."""
    import cv2
    from PIL import Image, UnidentifiedImageError

    path = Path(path)
    if not path.is_file():
        raise InputError(f"image {path}: no such file" if not path.exists() else f"image {path} is not a file")
    img = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if img is None:
        raise InputError(f"image {path} is not an image OpenCV can read (give a PNG or JPEG photo)")
    try:  # OpenCV decodes a truncated JPEG with a grey bottom and only a warning; Pillow refuses it
        with Image.open(path) as check:
            check.load()
    except UnidentifiedImageError:
        pass  # a format only OpenCV reads
    except (OSError, SyntaxError) as err:
        raise InputError(f"image {path} is truncated or damaged ({err}); give the whole file") from None
    h, w = img.shape[:2]
    if min(h, w) < MIN_IMAGE_SIDE:
        raise InputError(f"image {path} is {w}x{h} pixels: give a photo at least {MIN_IMAGE_SIDE} pixels on each "
                         "side (the robot's first view)")
    return np.ascontiguousarray(img[..., ::-1])


def sim_first_frame(nav_task: NavTask) -> np.ndarray:
    """The start observation of a sim task: the first frame of an empty route."""
    render = render_route(nav_task, np.zeros((0, 3), np.float32))
    return np.asarray(render.frames[0], dtype=np.uint8)


def sim_first_depth(nav_task: NavTask) -> np.ndarray:
    """(H, W) depth (m, along the view axis) of the head camera at the task's start: the robot's own depth
    sensor looking at I_0, rendered at I_0's size so its pixels line up with the RGB frame."""
    sim = NavSim(nav_task.scene(), get_embodiment(nav_task.embodiment), nav_task.start_pose)
    try:
        depth, *_ = sim.render_depth()
    finally:
        sim.close()
    return np.asarray(depth, dtype=np.float32)


def first_image(task: Task) -> np.ndarray | None:
    """I_0: the task's image, or for a sim task its rendered start view (the robot's own first look)."""
    if task.image is not None:
        return task.image
    return sim_first_frame(task.sim_task) if task.sim_task is not None else None


def first_depth(task: Task) -> np.ndarray | None:
    """I_0's depth: the task's own depth image, or for a sim task the head camera's; None for a photo without one."""
    if task.depth is not None:
        return task.depth
    return sim_first_depth(task.sim_task) if task.sim_task is not None else None


def task_from_nav(nav_task: NavTask, *, with_image: bool = True) -> Task:
    return Task(
        task_id=str(nav_task.task_id),
        instruction=str(nav_task.instruction),
        embodiment=str(nav_task.embodiment),
        image=sim_first_frame(nav_task) if with_image else None,
        sim_task=nav_task,
        category=str(nav_task.category),
    )


def sim_suite(embodiment: str, split: str = "train", *, with_image: bool = False) -> list[Task]:
    """The sim suite; first frames are rendered only when asked (photo generators such as `egomotion` need them)."""
    return [task_from_nav(t, with_image=with_image) for t in make_task_suite(embodiment, split)]


def sim_variants(embodiment: str, split: str, count: int, start: int | None = None, *,
                 with_image: bool = False) -> list[Task]:
    """`count` tasks beyond the suite on fresh scene seeds of `split` (`make_task_variants`, the suite's category
    mix), ids `<embodiment>_<split>v<start>_<category>_<index>`: more cases to study a failure class on (on
    train, so that val and test stay for measuring); `start` None: VARIANT_START."""
    start = VARIANT_START if start is None else start
    if count < 1:
        raise InputError(f"--variants {count}: give a number of tasks of at least 1")
    if start < 0:
        raise InputError(f"--variant-start {start}: give an offset of 0 or more into the split's seed stream")
    return [task_from_nav(t, with_image=with_image) for t in make_task_variants(embodiment, count, split, start=start)]


def sim_task_by_id(task_id: str) -> Task:
    """The sim task with id `<embodiment>_<split>_<category>_<index>`; only that category's suite is drawn."""
    emb, _, rest = task_id.partition("_")
    split, _, rest = rest.partition("_")
    category = rest.rpartition("_")[0]
    if emb in SUITES and split in SPLITS and category in SUITES[emb]:
        for t in make_task_suite(emb, split, category):
            if str(t.task_id) == task_id:
                return task_from_nav(t)
    raise InputError(f"no sim task {task_id!r}: ids read <embodiment>_<split>_<category>_<index>, "
                     "e.g. g1_val_straight_line_000 (embodiments g1, drone, wheeled; splits train, val, test, fresh)")


def task_from_flags(*, task: str | None, instruction: str | None, image: str | Path | None, embodiment: str | None,
                    goal_image: str | Path | None = None, task_id: str | None = None) -> Task:
    """The task of `imagine` / `run`: a sim task (`--task`, its wording replaceable with `--instruction`), or a
    photo with its instruction and embodiment; conflicting or missing flags are an `InputError`."""
    if instruction is not None and not instruction.strip():
        raise InputError("--instruction is empty or only whitespace: give the task in words")
    if task:
        given = [flag for flag, value in (("--image", image), ("--goal-image", goal_image), ("--embodiment", embodiment))
                 if value]
        if given:
            raise InputError(f"--task {task} is a sim task with its own first view and embodiment: drop "
                             f"{', '.join(given)}, or drop --task to imagine from your photo")
        sim = sim_task_by_id(task)
        if instruction:  # another wording of the same task; the simulator still checks the task's own goal
            sim.instruction = instruction
        return sim
    if not (instruction and image and embodiment):
        raise InputError("give --task TASK_ID, or --instruction, --image and --embodiment")
    return Task(task_id=task_id or Path(image).stem, instruction=instruction, embodiment=embodiment,
                image=read_image(image), goal_image=read_image(goal_image) if goal_image else None)


def unique_ids(tasks: list[Task]) -> list[Task]:
    """`tasks`, or an `InputError` naming ids that occur twice (a rerun would skip the second as finished)."""
    seen: set[str] = set()
    twice = sorted({t.task_id for t in tasks if t.task_id in seen or seen.add(t.task_id)})
    if twice:
        raise InputError(f"task ids occur more than once: {twice[:5]}{' ...' if len(twice) > 5 else ''}; give each "
                         "task its own 'task_id' (each names its output folder)")
    return tasks


def load_task_file(path: str | Path) -> list[Task]:
    """JSONL or YAML list of {task_id, instruction, embodiment, image, [goal_image], [category]};
    image paths are relative to the file. A {sim_task: id} row is that sim task; with an `instruction`, the
    same scene, start and goal asked in other words."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"task file {path}: no such file")
    import yaml

    try:
        text = path.read_text(encoding="utf-8")
        if path.suffix in (".yaml", ".yml"):
            rows = yaml.safe_load(text) or []
            rows = rows.get("tasks", rows) if isinstance(rows, dict) else rows
        else:
            rows = [json.loads(line) for line in text.splitlines() if line.strip()]
    except (UnicodeDecodeError, ValueError, yaml.YAMLError) as err:
        raise InputError(f"task file {path} does not parse ({type(err).__name__}: {err}); write one JSON object "
                         "per line (.jsonl), or a YAML list (.yaml)") from None
    tasks = []
    for i, row in enumerate(rows):
        if not isinstance(row, dict) or not ("sim_task" in row or str(row.get("instruction", "")).strip()):
            raise InputError(f"task file {path}, task {i}: give a non-empty 'instruction' (and 'image'), "
                             "or a 'sim_task' id")
        if "sim_task" in row:
            task = sim_task_by_id(str(row["sim_task"]))
            words = str(row.get("instruction", "")).strip()
            if words and task.sim_task is not None:
                task = replace(task, instruction=words, sim_task=replace(task.sim_task, instruction=words))
            tasks.append(task)
            continue
        embodiment = str(row.get("embodiment", "g1"))
        if embodiment not in EMBODIMENTS:
            raise InputError(f"task file {path}, task {i}: unknown embodiment {embodiment!r}; choose from "
                             f"{list(EMBODIMENTS)}")
        if not row.get("image"):
            raise InputError(f"task file {path}, task {i}: give an 'image' (the robot's first view, a path relative "
                             "to the file), or a 'sim_task' id")
        image = read_image(path.parent / row["image"])
        goal = read_image(path.parent / row["goal_image"]) if row.get("goal_image") else None
        tasks.append(Task(
            task_id=str(row.get("task_id", f"task_{i:04d}")), instruction=str(row["instruction"]),
            embodiment=embodiment, image=image, goal_image=goal, category=str(row.get("category", "")),
        ))
    return tasks


def parse_shard(spec: str | None) -> tuple[int, int]:
    """'I/N' -> (I, N) with 0 <= I < N; None -> (0, 1)."""
    if not spec:
        return 0, 1
    try:
        i, n = (int(x) for x in spec.split("/"))
    except ValueError:
        raise InputError(f"--shard must look like I/N, got {spec!r}") from None
    if n < 1 or not 0 <= i < n:
        raise InputError(f"--shard {spec!r}: need 0 <= I < N")
    return i, n


def shard(tasks: list[Task], index: int, count: int) -> list[Task]:
    """Round-robin split (task order is stable, so every shard sees a mix of task kinds)."""
    return [t for k, t in enumerate(tasks) if k % count == index]
