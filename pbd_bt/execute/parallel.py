"""Evaluation at scale: many simulated episodes, serially, on a process pool, or as Ray tasks.

One *episode* is one run of one tree in one scene with one robot and one seed, in a fresh world
(:func:`pbd_bt.execute.sim.runner.run_tree_in_sim`). :func:`run_episode` is the unit every
executor runs — in this process (``jobs=1``), in ``jobs`` worker processes
(:class:`concurrent.futures.ProcessPoolExecutor`), or as Ray tasks on an existing cluster
(``ray="auto"`` or an address; ``ray="local"`` starts one here). Episodes share nothing, so the
per-seed results do not depend on the executor: an episode's outcome is a function of (tree,
scene, robot, seed) alone; only wall-clock fields differ.

* :func:`evaluate` — one tree, one scene, K seeds (``pbd-bt evaluate-sim --jobs N | --ray ADDR``);
  returns the same :class:`~pbd_bt.execute.sim.runner.Evaluation` as the serial loop.
* :func:`evaluate_batch` — trees × scenes × robots × seeds from a batch file
  (``pbd-bt evaluate-batch BATCH.yaml``) → one table (:class:`BatchResult`: JSON and Markdown).
* :func:`bench_parallel` — episodes per minute with 1, 2 and N workers (``pbd-bt bench parallel``).

Batch file (``format: pbd_bt.batch/1``; paths relative to the file; read through
:func:`pbd_bt.yamlutil.load_yaml`: safe, bounded, line numbers in errors)::

    format: pbd_bt.batch/1
    trees: [../trees/watering_plant.yaml, ../trees/prepare_meal.yaml]
    scenes: [../sim_scenes/plant_watering.yaml]
    robots: [panda]            # optional (default: the scene's robot)
    seeds: 20                  # K seeds from 0, or {first: 100, count: 20}, or a list
    leaf_budget: 60            # optional: simulated seconds per skill

Nothing here imports the simulator until an episode runs; Ray is imported only for ``ray=``.
"""

from __future__ import annotations

import os
import statistics
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable, Mapping, Sequence

from pbd_bt.errors import InputError

BATCH_FORMAT = "pbd_bt.batch/1"
BATCH_RESULT_FORMAT = "pbd_bt.batch_result/1"
#: bounds on a batch file: at most this many episodes / list entries
MAX_EPISODES = 100_000
MAX_LIST = 1000
#: per-seed record fields that are wall-clock measurements (they differ between executors)
WALL_FIELDS = ("wall_time_s", "real_time_factor")


@dataclass(frozen=True)
class Episode:
    """One run to do: a tree (file path or :class:`~pbd_bt.tree.spec.TreeSpec`), a scene file,
    a robot (None: the scene's), a seed and the runner's options (picklable values)."""

    tree: Any
    scene: str
    seed: int
    robot: str | None = None
    remove: tuple[str, ...] = ()
    options: tuple[tuple[str, Any], ...] = ()
    report_path: str | None = None


def run_record(rep: Any, seed: int, robot: str | None = None) -> dict[str, Any]:
    """The per-seed record of ``evaluate-sim`` for a report (the fields of
    :func:`pbd_bt.execute.sim.runner.evaluate_seeds`, plus the robot)."""
    fail_leaf = next((l for l in rep.leaves if l.get("status") == "failure"), None)
    out = {"seed": int(seed), "success": bool(rep.success), "status": rep.status,
           "failed_leaf": fail_leaf.get("path") if fail_leaf else None,
           "reason": (fail_leaf or {}).get("reason") or (rep.last_failure or {}).get("reason"),
           "message": (fail_leaf or {}).get("message"),
           "sim_time_s": rep.sim_time_s, "wall_time_s": rep.wall_time_s,
           "real_time_factor": rep.real_time_factor, "duration_ratio": rep.duration_ratio,
           "particles_transferred": rep.particles_transferred,
           "fault": rep.world_state.get("fault")}
    if robot is not None:
        out["robot"] = robot
    return out


def run_episode(ep: Episode) -> dict[str, Any]:
    """Run one episode in this process; returns ``{"tree": name, "robot": name, "record":
    per-seed record, "pid": worker process, "cpu_s": CPU seconds the episode took in it}``
    (and writes the report to ``ep.report_path`` when given, the status picture beside it).
    The unit of every executor."""
    from pbd_bt.execute.sim.runner import run_tree_in_sim

    cpu0 = time.process_time()
    kwargs = dict(ep.options)
    if ep.robot is not None:
        import inspect

        if "robot" in inspect.signature(run_tree_in_sim).parameters:
            kwargs["robot"] = ep.robot
        elif ep.robot != "panda":
            raise InputError(f"robot {ep.robot!r}: this simulator runs the scene's Panda only")
    # The tree stage re-grounds a tree in a scene lacking some of its objects; the runner runs it.
    from pbd_bt.execute.sim.runner import grounded_tree

    tree, subs = grounded_tree(ep.tree, ep.scene, ep.remove)
    kwargs.setdefault("source", str(ep.tree) if isinstance(ep.tree, (str, Path)) else None)
    rep = run_tree_in_sim(tree, ep.scene, ep.seed, remove=ep.remove, substitutions=subs, **kwargs)
    if ep.report_path is not None:
        rep.write(ep.report_path)
        from pbd_bt.view.picture import write_beside

        write_beside(rep.to_json(), ep.report_path)  # the tree with final statuses and counts
    return {"tree": rep.tree, "robot": getattr(rep, "robot", ep.robot), "record": run_record(rep, ep.seed, ep.robot),
            "pid": os.getpid(), "cpu_s": time.process_time() - cpu0}


# ----------------------------------------------------------------------------------------------
# executors


#: what an episode imports on first use (simulator, planner, time-optimal timing, re-grounding):
#: imported once in the parent, forked workers start warm instead of paying ~2 CPU s each
_PRELOAD = ("pbd_bt.execute.sim.runner", "pbd_bt.execute.sim.world", "pbd_bt.execute.sim.env",
            "pbd_bt.execute.sim.planner", "pbd_bt.execute.sim.jobs", "pbd_bt.execute.sim.robots",
            "pbd_bt.tree.reground", "pbd_bt.view.picture", "sapien", "mplib", "toppra")


def _preload() -> None:
    """Import the simulator and load the plugin registries once in the parent (fork start)."""
    import importlib

    for name in _PRELOAD:
        importlib.import_module(name)
    from pbd_bt.execute.sim.jobs.registry import sim_job_registry
    from pbd_bt.skill.registry import default_registry

    default_registry()
    sim_job_registry().ensure_plugins()


#: math-library thread pools of a worker: one thread, so N workers use N cores, not N x cores
_ONE_THREAD = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


def _worker_init() -> None:
    for k, v in _ONE_THREAD.items():
        os.environ.setdefault(k, v)
    try:
        import torch

        torch.set_num_threads(1)
    except Exception:  # torch absent or already initialised: nothing to limit
        pass


def _ray_module() -> Any:
    try:
        import ray
    except ImportError:
        raise InputError("--ray needs Ray: pip install 'pbd-bt[ray]'") from None
    return ray


def _ray_connect(address: str, num_cpus: int | None = None) -> Any:
    """Connect to a Ray cluster: ``auto`` (the running one), an address (``HOST:PORT`` or
    ``ray://HOST:PORT``), or ``local`` (start one in this process, ``num_cpus`` workers)."""
    ray = _ray_module()
    if ray.is_initialized():
        return ray
    if address == "local":
        ray.init(num_cpus=num_cpus, include_dashboard=False, log_to_driver=False)
    else:
        ray.init(address=address, log_to_driver=False)
    return ray


def run_episodes(episodes: Sequence[Episode], *, jobs: int = 1, ray: str | None = None,
                 progress: Callable[[int, dict[str, Any]], None] | None = None) -> list[dict[str, Any]]:
    """Run ``episodes``; results in the order given. ``jobs``: worker processes (1: this
    process); ``ray``: a Ray address (``auto``, ``HOST:PORT``, ``local``) instead of the pool.
    ``progress(i, result)`` is called as each episode finishes."""
    if jobs < 1:
        raise InputError("--jobs must be >= 1")
    results: list[dict[str, Any] | None] = [None] * len(episodes)
    if ray is not None:
        rm = _ray_connect(ray, num_cpus=jobs if jobs > 1 else None)
        task = rm.remote(num_cpus=1)(run_episode)
        refs = [task.remote(ep) for ep in episodes]
        index = {ref: i for i, ref in enumerate(refs)}
        pending = list(refs)
        while pending:
            done, pending = rm.wait(pending, num_returns=1)
            for ref in done:
                i = index[ref]
                results[i] = rm.get(ref)
                if progress:
                    progress(i, results[i])
    elif jobs == 1 or len(episodes) <= 1:
        for i, ep in enumerate(episodes):
            results[i] = run_episode(ep)
            if progress:
                progress(i, results[i])
    else:
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor, as_completed

        # fork (default where available): workers inherit the imported simulator (seconds saved
        # per worker); the parent never builds a scene, so no PhysX state is copied. spawn
        # (PBD_BT_START_METHOD=spawn): fresh interpreters whose math libraries start with one
        # thread (the environment below is read when they load).
        method = os.environ.get("PBD_BT_START_METHOD") or (
            "fork" if "fork" in multiprocessing.get_all_start_methods() else "spawn")
        if method == "fork":
            _preload()
        ctx = multiprocessing.get_context(method)
        saved = {k: os.environ.get(k) for k in _ONE_THREAD}
        os.environ.update({k: os.environ.get(k) or v for k, v in _ONE_THREAD.items()})
        try:
            pool = ProcessPoolExecutor(max_workers=min(jobs, len(episodes)), mp_context=ctx,
                                       initializer=_worker_init)
        finally:
            for k, v in saved.items():
                if v is None:
                    os.environ.pop(k, None)
                else:
                    os.environ[k] = v
        with pool:
            futures = {pool.submit(run_episode, ep): i for i, ep in enumerate(episodes)}
            for fut in as_completed(futures):
                i = futures[fut]
                results[i] = fut.result()
                if progress:
                    progress(i, results[i])
    return [r for r in results if r is not None]


def _bar(total: int, desc: str, enabled: bool) -> tuple[Any, Callable[[int, dict[str, Any]], None] | None]:
    if not enabled:
        return None, None
    from tqdm import tqdm

    bar = tqdm(total=total, unit="episode", desc=desc)
    ok = [0, 0]

    def update(_i: int, result: dict[str, Any]) -> None:
        ok[0] += int(result["record"]["success"])
        ok[1] += 1
        bar.update(1)
        bar.set_postfix(success=f"{ok[0]}/{ok[1]}")

    return bar, update


def evaluate(tree: Any, scene: str | Path, seeds: Iterable[int], *, jobs: int = 1, ray: str | None = None,
             robot: str | None = None, remove: Iterable[str] = (), report_dir: str | Path | None = None,
             progress: bool = False, **options: Any) -> Any:
    """``evaluate-sim``: run ``tree`` once per seed; per-seed results identical for any ``jobs``
    or ``ray`` (wall-clock fields aside). Returns an :class:`~pbd_bt.execute.sim.runner.Evaluation`.

    Args:
        tree: tree file path or :class:`~pbd_bt.tree.spec.TreeSpec`.
        scene: scene file.
        seeds: the seeds, each a fresh world.
        jobs: worker processes (1: serial, in this process).
        ray: Ray address (``auto``, ``HOST:PORT``, ``ray://...``, or ``local``) to run the seeds
            as Ray tasks instead.
        robot: robot name (default: the scene's).
        remove: objects left out of the scene.
        report_dir: write each run's report there (``seedNNNN.report.json``).
        progress: a progress bar.
        **options: the runner's (``time_budget_per_leaf``, ``inject``, ``max_ticks``, ...).
    """
    from pbd_bt.execute.sim.runner import Evaluation

    seeds = [int(s) for s in seeds]
    opts = tuple(sorted(options.items()))
    if report_dir is not None:
        Path(report_dir).mkdir(parents=True, exist_ok=True)
    eps = [Episode(tree=str(tree) if isinstance(tree, Path) else tree, scene=str(scene), seed=s,
                   robot=robot, remove=tuple(remove), options=opts,
                   report_path=str(Path(report_dir) / f"seed{s:04d}.report.json") if report_dir else None)
           for s in seeds]
    bar, update = _bar(len(eps), "evaluate-sim", progress)
    try:
        results = run_episodes(eps, jobs=jobs, ray=ray, progress=update)
    finally:
        if bar is not None:
            bar.close()
    runs = [r["record"] for r in results]
    name = results[0]["tree"] if results else str(tree)
    return Evaluation(name, str(scene), seeds, sum(int(r["success"]) for r in runs), runs, list(remove),
                      robot or (results[0].get("robot") if results else None) or "panda")


def deterministic_runs(runs: Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """Per-seed records without wall-clock fields: equal across executors for the same seeds."""
    return [{k: v for k, v in r.items() if k not in WALL_FIELDS} for r in runs]


# ----------------------------------------------------------------------------------------------
# batches


@dataclass(frozen=True)
class BatchSpec:
    """A parsed batch file: the cross product trees × scenes × robots × seeds."""

    trees: tuple[str, ...]
    scenes: tuple[str, ...]
    robots: tuple[str | None, ...]
    seeds: tuple[int, ...]
    options: tuple[tuple[str, Any], ...] = ()
    source: str | None = None

    @property
    def n_episodes(self) -> int:
        return len(self.trees) * len(self.scenes) * len(self.robots) * len(self.seeds)


_NAME_LIST = {"type": "array", "minItems": 1, "maxItems": MAX_LIST,
              "items": {"type": "string", "minLength": 1, "maxLength": 4096}}
_SEED = {"type": "integer", "minimum": 0}
#: JSON Schema of a batch file (checked by :func:`pbd_bt.reading.validate_schema`: errors name
#: the field, its line and what was expected)
BATCH_SCHEMA: dict[str, Any] = {
    "type": "object", "additionalProperties": False, "required": ["format", "trees", "scenes"],
    "properties": {
        "format": {"const": BATCH_FORMAT},
        "trees": _NAME_LIST, "scenes": _NAME_LIST, "robots": _NAME_LIST,
        "seeds": {"description": "a count K >= 1, {first: S, count: K} or a list of seeds >= 0",
                  "anyOf": [{"type": "integer", "minimum": 1, "maximum": MAX_EPISODES},
                            {"type": "object", "additionalProperties": False, "required": ["count"],
                             "properties": {"first": _SEED,
                                            "count": {"type": "integer", "minimum": 1, "maximum": MAX_EPISODES}}},
                            {"type": "array", "minItems": 1, "maxItems": MAX_EPISODES, "items": _SEED}]},
        "leaf_budget": {"type": "number", "exclusiveMinimum": 0, "maximum": 3600},
    },
}


def parse_batch(text: str, path: str = "<string>") -> BatchSpec:
    """Read a batch file (see the module docstring); errors name the file and line."""
    from pbd_bt.reading import validate_schema
    from pbd_bt.yamlutil import load_yaml

    data, lines = load_yaml(text, path)
    if not isinstance(data, dict):
        raise InputError("a batch file is a mapping", path=path, line=1, expected=f"format: {BATCH_FORMAT}")
    for key in data:  # an unknown key is reported at its own line
        if key not in BATCH_SCHEMA["properties"]:
            raise InputError(f"unknown key {key!r}", path=path, line=lines.get((key,)),
                             expected="one of " + ", ".join(BATCH_SCHEMA["properties"]))
    validate_schema(data, BATCH_SCHEMA, path, lines=lines)
    base = Path(path).parent if path != "<string>" else Path(".")

    def files(key: str) -> list[str]:
        out = []
        for i, item in enumerate(data[key]):
            p = Path(item) if Path(item).is_absolute() else base / item
            if not p.is_file():
                raise InputError(f"{key}[{i}]: no such file {item!r}", path=path,
                                 line=lines.get((key, i)), expected="a path relative to the batch file")
            out.append(str(p))
        return out

    s = data.get("seeds", 10)
    if isinstance(s, int):
        seeds = list(range(s))
    elif isinstance(s, dict):
        seeds = list(range(s.get("first", 0), s.get("first", 0) + s["count"]))
    else:
        seeds = list(s)
    options = {"time_budget_per_leaf": float(data["leaf_budget"])} if "leaf_budget" in data else {}
    robots: list[str | None] = list(data.get("robots") or [None])
    spec = BatchSpec(tuple(files("trees")), tuple(files("scenes")), tuple(robots), tuple(seeds),
                     tuple(sorted(options.items())), source=path)
    if spec.n_episodes > MAX_EPISODES:
        raise InputError(f"{spec.n_episodes} episodes (trees x scenes x robots x seeds; limit {MAX_EPISODES})",
                         path=path)
    return spec


def load_batch(path: str | Path) -> BatchSpec:
    """Read and check a batch file (bounded read: :func:`pbd_bt.reading.read_bytes`)."""
    from pbd_bt.reading import YAML_CONFIG, read_bytes

    raw = read_bytes(path, limits=YAML_CONFIG)
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise InputError(f"not UTF-8 text ({exc.reason} at byte {exc.start})", path=str(path)) from None
    return parse_batch(text, str(path))


@dataclass
class BatchResult:
    """One row per (tree, scene, robot): successes over the seeds, Wilson 95 % interval, median
    simulated time; ``runs`` keeps every per-seed record."""

    rows: list[dict[str, Any]]
    runs: list[dict[str, Any]]
    episodes: int
    wall_time_s: float
    executor: str
    source: str | None = None
    failures: dict[str, int] = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        return {"format": BATCH_RESULT_FORMAT, "source": self.source, "episodes": self.episodes,
                "executor": self.executor, "wall_time_s": round(self.wall_time_s, 3),
                "episodes_per_min": round(60.0 * self.episodes / self.wall_time_s, 2) if self.wall_time_s > 0 else None,
                "rows": self.rows, "runs": self.runs}

    def markdown(self) -> str:
        lines = ["| tree | scene | robot | successes | rate | 95 % Wilson CI | median sim time (s) | failures |",
                 "|---|---|---|---|---|---|---|---|"]
        for r in self.rows:
            fails = ", ".join(f"{k} {v}" for k, v in sorted(r["failure_reasons"].items())) or "—"
            lines.append(f"| {r['tree']} | {r['scene']} | {r['robot'] or 'scene default'} | "
                         f"{r['successes']}/{r['n']} | {r['success_rate']:.0%} | "
                         f"{r['wilson95'][0]:.0%}–{r['wilson95'][1]:.0%} | {r['sim_time_s_median']:.2f} | {fails} |")
        return "\n".join(lines) + "\n"


def evaluate_batch(batch: BatchSpec | str | Path, *, jobs: int = 1, ray: str | None = None,
                   progress: bool = False) -> BatchResult:
    """Run every episode of a batch (trees × scenes × robots × seeds) and tabulate."""
    from pbd_bt.execute.sim.runner import wilson_interval

    spec = batch if isinstance(batch, BatchSpec) else load_batch(batch)
    eps = [Episode(tree=t, scene=s, seed=seed, robot=r, options=spec.options)
           for t in spec.trees for s in spec.scenes for r in spec.robots for seed in spec.seeds]
    bar, update = _bar(len(eps), "evaluate-batch", progress)
    t0 = time.perf_counter()
    try:
        results = run_episodes(eps, jobs=jobs, ray=ray, progress=update)
    finally:
        if bar is not None:
            bar.close()
    wall = time.perf_counter() - t0
    cells: dict[tuple[str, str, str | None], list[dict[str, Any]]] = {}
    names: dict[str, str] = {}
    runs = []
    for ep, res in zip(eps, results):
        names[ep.tree] = res["tree"]
        rec = dict(res["record"], tree=ep.tree, scene=ep.scene, robot=ep.robot)
        runs.append(rec)
        cells.setdefault((ep.tree, ep.scene, ep.robot), []).append(rec)
    rows = []
    for (t, s, r), recs in cells.items():
        k = sum(int(x["success"]) for x in recs)
        lo, hi = wilson_interval(k, len(recs))
        reasons: dict[str, int] = {}
        for x in recs:
            if not x["success"]:
                reasons[str(x.get("reason"))] = reasons.get(str(x.get("reason")), 0) + 1
        rows.append({"tree": names.get(t, Path(t).stem), "tree_file": t, "scene": Path(s).stem, "scene_file": s,
                     "robot": r, "n": len(recs), "successes": k, "success_rate": k / len(recs),
                     "wilson95": [lo, hi], "failure_reasons": reasons,
                     "sim_time_s_median": statistics.median(x["sim_time_s"] for x in recs)})
    executor = f"ray:{ray}" if ray else (f"processes:{jobs}" if jobs > 1 else "serial")
    return BatchResult(rows=rows, runs=runs, episodes=len(eps), wall_time_s=wall, executor=executor,
                       source=spec.source)


# ----------------------------------------------------------------------------------------------
# bench


def bench_parallel(quick: bool = False, workers: Sequence[int] | None = None, *, tree: str | None = None,
                   scene: str | None = None, seeds: Sequence[int] | None = None) -> dict[str, Any]:
    """Episodes per minute of ``evaluate`` with 1, 2 and N (= CPU count) worker processes, on
    the watering tree (``trees/watering_plant.yaml`` in ``sim_scenes/plant_watering.yaml``;
    4 seeds with ``quick``, else 12), the same seeds for each; ``*_same_results``: the
    per-seed results equal those of the first worker count."""
    from pbd_bt.resources import data_dir

    tree = tree or str(data_dir("trees") / "watering_plant.yaml")
    scene = scene or str(data_dir("sim_scenes") / "plant_watering.yaml")
    n_cpu = os.cpu_count() or 1
    counts = sorted(set(workers or [1, 2, n_cpu]))
    seeds = list(seeds) if seeds is not None else list(range(4 if quick else 12))
    out: dict[str, Any] = {"episodes": len(seeds), "cpus": n_cpu}
    base = None
    serial_cpu = None
    eps = [Episode(tree=tree, scene=scene, seed=int(s)) for s in seeds]
    # one untimed episode first: the serial count and the forked workers all start warm (a
    # worker forked from a cold parent pays this once, like the parent's first episode)
    run_episode(eps[0])
    for w in counts:
        t0 = time.perf_counter()
        results = run_episodes(eps, jobs=w)
        wall = time.perf_counter() - t0
        runs = deterministic_runs([r["record"] for r in results])
        base = base or runs
        per_worker: dict[int, float] = {}
        for r in results:
            per_worker[r["pid"]] = per_worker.get(r["pid"], 0.0) + r["cpu_s"]
        serial_cpu = serial_cpu or sum(per_worker.values())
        out[f"workers_{w}_episodes_per_min"] = round(60.0 * len(seeds) / wall, 1)
        out[f"workers_{w}_wall_s"] = round(wall, 2)
        out[f"workers_{w}_same_results"] = runs == base
        # the busiest worker's CPU seconds over the first count's total: the wall-time ratio the
        # pool reaches on free cores (wall times on a shared machine depend on the other load)
        out[f"workers_{w}_cpu_s"] = round(sum(per_worker.values()), 2)
        out[f"workers_{w}_cpu_bound_ratio"] = round(max(per_worker.values()) / serial_cpu, 3)
    return out
