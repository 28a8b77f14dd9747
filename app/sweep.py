"""Sweeps: a grid of simulations (models x methods x dt x durations x initial states),
one result row per cell, run through any ``concurrent.futures.Executor``.

A spec is JSON::

    {"name": "steppers",
     "models": ["clebsch_ellipsoid", "my/body.xml",
                {"ellipsoid": {"semi_axes": [0.3, 0.2, 0.1], "density": 800,
                               "fluid_density": 1000}}],
     "methods": ["splitting4", "rk4", "mujoco-builtin"],
     "dt": [0.01, 0.005],
     "duration": 10,
     "initial_states": ["model", [0.1, 0, 0, 0.5, 1, 0.2],
                        {"random": {"count": 100, "seed": 0, "scale": [0.5, 0.5, 0.5, 2, 2, 2]}}],
     "record_every": 1}

``models``: ready model names, MJCF paths (relative ones from the spec's folder), or
generated ellipsoids (semi-axes, body density, fluid density, optional ``inertia``: solid
homogeneous by default; with ``"clebsch": true`` the inertia given as ``null``, by default
the first, is chosen by Clebsch's condition). ``dt`` and
``duration``: a number or a list. ``initial_states``: ``"model"`` (the model's own
start), an explicit free-joint ``qvel`` (world linear, body angular), or ``count``
velocities drawn uniformly from ``[-scale, scale]`` per component from ``seed``.
``record_every``: the sampling of the integrals whose worst drift is reported.

A cell is identified by a stable hash of what it computes (model as written in the
spec and, for a model file, the SHA-256 of its contents; method, dt, duration, initial
``qvel``, ``record_every``), so a results file can be resumed by any later run of a spec
that contains the same cells, and an edited model file is run again.

Rows go to a JSON Lines file as chunks of cells finish, one flushed line per cell;
the file is only ever appended to, so a sweep stopped at any point keeps what it did.
"""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import dataclasses
import hashlib
import itertools
import json
import math
import multiprocessing
import os
import signal
import tempfile
import threading
import time
from collections.abc import Callable, Iterable
from pathlib import Path

from clebsch import models as model_layer

SPEC_KEYS = ("name", "models", "methods", "dt", "duration", "initial_states", "record_every")
RANDOM_KEYS = ("count", "seed", "scale")
ELLIPSOID_KEYS = ("semi_axes", "density", "fluid_density", "clebsch", "inertia")
#: the cell's parameters as they appear first in each row
ROW_PARAMS = ("hash", "model", "model_sha256", "method", "dt", "duration", "state", "qvel",
              "record_every")
#: keys of a row that measure the machine, not the physics
TIMING_KEYS = ("wall_s",)
SWEEPS_DIR = Path(__file__).resolve().parent / "sweeps"  # the ready specs
DASK_CONNECT_TIMEOUT_S = 5
# bounds on a spec's sizes, far above any useful sweep, so that a typo is refused at
# once rather than running for ever, exhausting memory or failing in every cell
MAX_RANDOM_STATES = 10**6
MAX_RECORD_EVERY = 10**9
MAX_CELL_STEPS = 10**9


# --------------------------------------------------------------------------- spec


def known_methods() -> tuple[str, ...]:
    """Method names a cell may use (those of ``plugin.simulation``)."""
    from clebsch.plugin.simulation import methods

    return tuple(methods())


def _fail(where: str, message: str):
    raise ValueError(f"{where}: {message}")


def _number(where, value, *, positive=False) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        _fail(where, f"{value!r} is not a finite number")
    if positive and value <= 0:
        _fail(where, f"{value!r} is not positive")
    return float(value)


def _list(value) -> list:
    return list(value) if isinstance(value, list) else [value]


def _check_keys(where, obj, known):
    if not isinstance(obj, dict):
        _fail(where, f"expected an object, got {obj!r}")
    for key in obj:
        if key not in known:
            _fail(where, f"unknown key {key!r} (known: {', '.join(known)})")


def _model_entry(where, entry):
    if isinstance(entry, str) and entry:
        return entry
    if isinstance(entry, dict):
        _check_keys(where, entry, ("ellipsoid",))
        body = entry.get("ellipsoid")
        _check_keys(f"{where}.ellipsoid", body, ELLIPSOID_KEYS)
        for key in ELLIPSOID_KEYS[:3]:
            if key not in body:
                _fail(f"{where}.ellipsoid", f"missing key {key!r}")
        axes = body["semi_axes"]
        if not isinstance(axes, list) or len(axes) != 3:
            _fail(f"{where}.ellipsoid.semi_axes", f"{axes!r} is not three numbers")
        out = {
            "semi_axes": [_number(f"{where}.ellipsoid.semi_axes", r, positive=True) for r in axes],
            "density": _number(f"{where}.ellipsoid.density", body["density"], positive=True),
            "fluid_density": _number(f"{where}.ellipsoid.fluid_density",
                                     body["fluid_density"], positive=True)}
        clebsch = body.get("clebsch", False)
        if not isinstance(clebsch, bool):
            _fail(f"{where}.ellipsoid.clebsch", f"{clebsch!r} is not true or false")
        if clebsch:  # only when set, so that the plain body's hash does not depend on it
            out["clebsch"] = True
        if "inertia" in body:
            out["inertia"] = _inertia(f"{where}.ellipsoid.inertia", body["inertia"], clebsch)
        return {"ellipsoid": out}
    _fail(where, f"{entry!r} is not a model name, a path or {{\"ellipsoid\": {{...}}}}")


def _inertia(where: str, value, clebsch: bool) -> list:
    """Three positive inertias; with ``"clebsch": true`` one of them ``null`` (designed)."""
    if not isinstance(value, list) or len(value) != 3:
        _fail(where, f"{value!r} is not three numbers")
    nulls = sum(v is None for v in value)
    if nulls != (1 if clebsch else 0):
        want = "two numbers and one null (the designed one)" if clebsch else "three numbers"
        _fail(where, f"{value!r}: give {want}")
    return [None if v is None else _number(where, v, positive=True) for v in value]


def random_states(count: int, seed: int, scale) -> list[list[float]]:
    """``count`` initial ``qvel`` drawn uniformly from ``[-scale, scale]`` per component.

    Built from PCG64's raw 64-bit stream (stable across numpy versions and platforms)
    with exact arithmetic only, so the same seed gives bit-identical states anywhere."""
    import numpy as np

    raw = np.random.PCG64(seed).random_raw(6 * count).reshape(count, 6)
    u = (raw >> np.uint64(11)).astype(np.float64) * 2.0 ** -53  # exact, in [0, 1)
    return ((2.0 * u - 1.0) * np.asarray(scale, dtype=float)).tolist()


def _states(where, entries) -> list[tuple[str, list[float] | None]]:
    """Initial states as (label, qvel or None for the model's own)."""
    out = []
    for i, entry in enumerate(_list(entries)):
        w = f"{where}[{i}]"
        if entry == "model":
            out.append(("model", None))
        elif isinstance(entry, list):
            if len(entry) != 6:
                _fail(w, f"qvel {entry!r} is not six numbers (vx, vy, vz, wx, wy, wz)")
            out.append((f"explicit:{i}", [_number(w, v) for v in entry]))
        elif isinstance(entry, dict):
            _check_keys(w, entry, ("random",))
            rnd = entry.get("random")
            _check_keys(f"{w}.random", rnd, RANDOM_KEYS)
            count, seed = rnd.get("count"), rnd.get("seed", 0)
            for key, v in (("count", count), ("seed", seed)):
                if isinstance(v, bool) or not isinstance(v, int) or v < 0:
                    _fail(f"{w}.random.{key}", f"{v!r} is not a non-negative integer")
            if count > MAX_RANDOM_STATES:
                _fail(f"{w}.random.count", f"{count!r} is more than {MAX_RANDOM_STATES:,}")
            scale = rnd.get("scale", 1.0)
            if isinstance(scale, list):
                if len(scale) != 6:
                    _fail(f"{w}.random.scale", f"{scale!r} is not one or six numbers")
                scale = [_number(f"{w}.random.scale", s, positive=True) for s in scale]
            else:
                scale = _number(f"{w}.random.scale", scale, positive=True)
            for k, q in enumerate(random_states(count, seed, scale)):
                out.append((f"random:{seed}:{k}", q))
        else:
            _fail(w, f"{entry!r} is not \"model\", six numbers or {{\"random\": {{...}}}}")
    return out


def cell_hash(params: dict) -> str:
    """Stable identity of a cell: SHA-256 of its canonical JSON (floats by repr)."""
    text = json.dumps(params, sort_keys=True, separators=(",", ":"), allow_nan=False)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


@dataclasses.dataclass(frozen=True)
class Spec:
    name: str
    models: tuple
    methods: tuple[str, ...]
    dt: tuple[float, ...]
    duration: tuple[float, ...]
    states: tuple[tuple[str, list[float] | None], ...]
    record_every: int
    folder: Path  # relative model paths are read from here

    def cells(self) -> list[dict]:
        """The grid, in spec order, one dict per distinct cell."""
        cells, seen, digests = [], set(), {}
        for model, method, dt, duration, (label, qvel) in itertools.product(
                self.models, self.methods, self.dt, self.duration, self.states):
            path = _model_path(model, self.folder)
            params = {"model": model, "method": method, "dt": dt, "duration": duration,
                      "qvel": qvel, "record_every": self.record_every}
            if path not in digests:
                digests[path] = _file_digest(path)
            digest = digests[path]
            if digest is not None:  # a file that cannot be read fails in its cell
                params["model_sha256"] = digest
            h = cell_hash(params)
            if h in seen:
                continue
            seen.add(h)
            cells.append({"hash": h, **params, "model_sha256": digest, "state": label,
                          "model_path": path})
        return cells


def _file_digest(model_path) -> str | None:
    """SHA-256 of a model file's bytes; ``None`` for a generated ellipsoid or a model
    that does not resolve to a readable file."""
    if model_path is None:
        return None
    from clebsch.plugin.mjcf import resolve
    try:
        return hashlib.sha256(resolve(model_path).read_bytes()).hexdigest()
    except (ValueError, OSError):
        return None


def _model_path(model, folder: Path):
    """Where a worker loads a model from: a name stays a name, a relative path is
    taken from the spec's folder, a generated ellipsoid is written by the worker."""
    if not isinstance(model, str):
        return None
    looks_like_path = model.endswith(".xml") or os.sep in model or "/" in model
    if looks_like_path and not Path(model).is_absolute():
        return str((folder / model).resolve())
    return model


def parse_spec(data, where: str = "spec", folder: str | os.PathLike = ".") -> Spec:
    """Validate a spec (a dict) and return it; ``ValueError`` naming the key otherwise."""
    _check_keys(where, data, SPEC_KEYS)
    for key in ("models", "methods", "dt", "duration"):
        if key not in data:
            _fail(where, f"missing key {key!r}")
    name = data.get("name", "sweep")
    if not isinstance(name, str):
        _fail(f"{where}.name", f"{name!r} is not a string")
    models = tuple(_model_entry(f"{where}.models[{i}]", m)
                   for i, m in enumerate(_list(data["models"])))
    known = known_methods()
    methods = []
    for i, m in enumerate(_list(data["methods"])):
        if not isinstance(m, str) or m not in known:
            _fail(f"{where}.methods[{i}]", f"unknown method {m!r} (known: {', '.join(known)})")
        methods.append(m)
    dts = tuple(_number(f"{where}.dt[{i}]", v, positive=True)
                for i, v in enumerate(_list(data["dt"])))
    durations = tuple(_number(f"{where}.duration[{i}]", v, positive=True)
                      for i, v in enumerate(_list(data["duration"])))
    states = tuple(_states(f"{where}.initial_states", data.get("initial_states", ["model"])))
    record_every = data.get("record_every", 1)
    if isinstance(record_every, bool) or not isinstance(record_every, int) or record_every < 1:
        _fail(f"{where}.record_every", f"{record_every!r} is not a positive integer")
    if record_every > MAX_RECORD_EVERY:
        _fail(f"{where}.record_every", f"{record_every!r} is more than {MAX_RECORD_EVERY:,}")
    for (i, dt), (j, duration) in itertools.product(enumerate(dts), enumerate(durations)):
        if duration / dt > MAX_CELL_STEPS:
            _fail(f"{where}.dt[{i}]", f"{dt:g} with duration[{j}] {duration:g} is "
                  f"{duration / dt:.3g} steps a cell, more than {MAX_CELL_STEPS:,}")
    for key, axis in (("models", models), ("methods", methods), ("dt", dts),
                      ("duration", durations), ("initial_states", states)):
        if not axis:
            _fail(where, f"empty grid: {key!r} has no entries")
    return Spec(name, models, tuple(methods), dts, durations, states, record_every,
                Path(folder))


def find_spec(name_or_path: str | os.PathLike) -> Path:
    """A spec file by path, or a ready one in ``app/sweeps`` by name."""
    return model_layer.ready_file(name_or_path, SWEEPS_DIR, "--spec", "spec")


def load_spec(name_or_path: str | os.PathLike) -> Spec:
    path = find_spec(name_or_path)
    data = model_layer.read_json(path, "--spec")
    return parse_spec(data, where=f"spec {path.name!r}", folder=path.parent)


# --------------------------------------------------------------------------- cells


def generated_mjcf(model: dict) -> str:
    """The MJCF of a generated ellipsoid: a solid homogeneous body of the given
    density, or with the given ``"inertia"``; with ``"clebsch": true`` the inertia given
    as ``null`` (the first one by default) is chosen by Clebsch's condition."""
    from clebsch.models import ellipsoid as el

    b = model["ellipsoid"]
    mass = b["density"] * el.volume(b["semi_axes"])
    inertia = b.get("inertia")
    if inertia is None:
        inertia = el.homogeneous_inertia(b["semi_axes"], mass)
        if b.get("clebsch"):  # the first inertia designed, the other two homogeneous
            inertia = [None, inertia[1], inertia[2]]
    if b.get("clebsch"):
        inertia = el.clebsch_inertia(b["semi_axes"], b["fluid_density"], mass, inertia)
    body = el.EllipsoidBody(name="body", semi_axes=tuple(b["semi_axes"]), mass=mass,
                            inertia=tuple(float(v) for v in inertia))
    return el.write_mjcf(f"sweep-{model_label(model)}", [body], b["fluid_density"])


@contextlib.contextmanager
def _model_file(cell: dict):
    """The MJCF path of a cell's model; a generated one lives only while it loads."""
    if cell["model_path"] is not None:
        yield cell["model_path"]
        return
    with tempfile.TemporaryDirectory(prefix="clebsch-sweep-") as tmp:
        path = Path(tmp) / f"ellipsoid-{cell_hash(cell['model'])}.xml"
        path.write_text(generated_mjcf(cell["model"]))
        yield str(path)


def model_label(model) -> str:
    if isinstance(model, str):
        return model
    b = model["ellipsoid"]
    axes = "x".join(f"{r:g}" for r in b["semi_axes"])
    kind = "clebsch-ellipsoid" if b.get("clebsch") else "ellipsoid"
    return f"{kind}({axes},{b['density']:g}/{b['fluid_density']:g})"


def _row_params(cell: dict) -> dict:
    return {k: cell[k] for k in ROW_PARAMS}


def run_cell(cell: dict) -> dict | None:
    """One simulation -> one row. Errors become a failed row; ``None`` if the run was
    interrupted (the cell stays missing, so ``--resume`` runs it again)."""
    from clebsch.plugin.simulation import Simulation

    row = _row_params(cell)
    start = time.perf_counter()
    try:
        with _model_file(cell) as model:
            sim = Simulation(model, cell["method"], cell["dt"], qvel=cell["qvel"])
        result = sim.run(cell["duration"], record_every=cell["record_every"])
        if result.interrupted:
            return None
        summary = result.summary()
        for name, s in summary.items():  # a non-finite drift is a failure, not a number
            if not all(math.isfinite(v) for v in s.values() for v in _flat(v)):
                raise FloatingPointError(f"integral {name} is not finite: {s}")
        row.update(status="ok", steps=int(result.steps), wall_s=float(result.wall_s),
                   integrals=summary, error=None)
    except Exception as exc:  # noqa: BLE001 - a failing cell is data, the sweep goes on
        row.update(status="failed", steps=None, wall_s=time.perf_counter() - start,
                   integrals=None, error=_one_line(exc))
    return row


def _flat(v):
    return v if isinstance(v, list) else [v]


def run_cells(cells: list[dict]) -> list[dict]:
    """A chunk of cells, back to back in this process (the unit sent to a worker)."""
    rows = []
    for cell in cells:
        row = run_cell(cell)
        if row is not None:
            rows.append(row)
    return rows


#: what setting up a cell (compiling its model) costs, in steps of a native stepper
CELL_SETUP_STEPS = 1000


def cell_steps(cell: dict) -> int:
    return max(1, round(cell["duration"] / cell["dt"]))


def cell_cost(cell: dict) -> int:
    return cell_steps(cell) + CELL_SETUP_STEPS


def chunks(cells: list[dict], workers: int, min_steps: int = 20_000,
           per_worker: int = 16) -> list[list[dict]]:
    """Deal ``cells`` into chunks: about ``per_worker`` chunks per worker for balance,
    none costing less than ``min_steps`` (steps plus set-up) so that sending a chunk
    costs little against running it. Chunk ``k`` takes every ``n``-th cell from ``k``
    on, so each chunk holds the same mix of methods and steps and the chunks cost
    about the same whatever a method's cost per step."""
    if not cells:  # nothing left (a --resume of a finished sweep)
        return []
    total = sum(cell_cost(c) for c in cells)
    n = max(1, min(len(cells), workers * per_worker, total // max(1, min_steps)))
    return [cells[k::n] for k in range(n)]


# --------------------------------------------------------------------------- results


def read_rows(path: str | os.PathLike) -> list[dict]:
    """Rows of a results file. A last line cut short (a sweep killed while writing)
    is ignored; any other line that is not a row is an error naming the line."""
    p = Path(path)
    try:
        text = p.read_text()
    except UnicodeDecodeError:
        raise ValueError(f"{str(p)!r} is not a text file") from None
    lines = text.split("\n")
    rows = []
    for i, line in enumerate(lines, 1):
        if not line.strip():
            continue
        try:
            row = json.loads(line)
        except json.JSONDecodeError:
            if i == len(lines):  # no newline after it: cut short
                continue
            raise ValueError(f"{str(p)!r} line {i} is not a JSON row") from None
        if not isinstance(row, dict):
            raise ValueError(f"{str(p)!r} line {i} is not a sweep row (not an object)")
        results = ("wall_s", "integrals") if row.get("status") == "ok" else ("error",)
        missing = [k for k in (*ROW_PARAMS, "status", *results) if k not in row]
        if missing:  # the report and --resume read these
            raise ValueError(f"{str(p)!r} line {i} is not a sweep row (no "
                             f"{', '.join(map(repr, missing))})")
        rows.append(row)
    return rows


def _drop_partial_line(path: Path):
    """Cut a last line left half-written by a kill, so that appending starts clean."""
    with open(path, "rb+") as f:
        data = f.read()
        if data and not data.endswith(b"\n"):
            f.truncate(data.rfind(b"\n") + 1)


@dataclasses.dataclass
class Outcome:
    total: int = 0
    done: int = 0
    failed: int = 0
    skipped: int = 0
    lost: int = 0  # cells of chunks whose worker failed as a whole: not recorded
    first_error: str | None = None
    wall_s: float = 0.0
    interrupted: bool = False

    @property
    def missing(self) -> int:
        return self.total - self.done - self.skipped

    def line(self) -> str:
        """``done`` counts the cells run now, failed ones included."""
        text = (f"sweep: {self.total} cells: {self.done - self.failed} done, {self.failed} "
                f"failed, {self.skipped} skipped by --resume")
        if self.missing:
            text += f", {self.missing} missing (run again with --resume)"
        text += f"; {self.wall_s:.1f} s"
        if self.first_error:
            text += f"; first error: {self.first_error}"
        return text


# --------------------------------------------------------------------------- executors


def _worker_init():
    # Ctrl-C reaches the whole process group: only the parent handles it, so that a
    # worker never reports a half-run cell as done.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    # MuJoCo's warnings would go to a MUJOCO_LOG.TXT in the current folder; an unstable
    # run already fails its cell with the reason
    import mujoco
    mujoco.set_mju_user_warning(lambda message: None)
    # A parent killed outright (SIGKILL) cannot stop its pool: leave with it.
    parent = os.getppid()

    def watch():
        while os.getppid() == parent:
            time.sleep(0.5)
        os._exit(1)

    threading.Thread(target=watch, daemon=True, name="sweep-parent-watch").start()


def process_pool(workers: int | None = None) -> cf.ProcessPoolExecutor:
    """Fresh interpreters (spawn): each worker imports the package, which registers
    the native plugin; nothing is inherited from the parent."""
    return cf.ProcessPoolExecutor(max_workers=workers or os.cpu_count() or 1,
                                  mp_context=multiprocessing.get_context("spawn"),
                                  initializer=_worker_init)


async def _ask_scheduler_identity(address: str, timeout: float) -> dict:
    from distributed.comm import connect

    comm = await connect(address, timeout=timeout)
    try:
        await comm.write({"op": "identity", "reply": True})
        return await comm.read()
    finally:
        comm.abort()


def _check_scheduler(address: str, timeout: float):
    """Ask ``address`` who it is, all within ``timeout`` seconds. ``distributed``'s own
    connect waits without limit for the handshake of a server that accepts and stays
    silent, and reads a length from any bytes sent (a banner: exabytes to allocate),
    so the sync ``Client`` is made only once a scheduler has answered."""
    import asyncio

    from distributed.comm import get_address_host_port

    try:
        get_address_host_port(address)  # the address itself, before any network
    except ValueError as exc:
        raise ValueError(f"--scheduler: {address!r} is not an address of a Dask scheduler "
                         f"({exc})") from None

    def refuse(reason: str):
        raise ValueError(f"--scheduler: {address!r} did not answer as a Dask scheduler "
                         f"within {timeout:g} s ({reason})") from None

    try:
        reply = asyncio.run(asyncio.wait_for(_ask_scheduler_identity(address, timeout),
                                             timeout))
    except TimeoutError:
        refuse("no answer")
    except OSError as exc:  # refused, reset, closed
        refuse(_one_line(exc)[:200])
    except Exception:  # noqa: BLE001 - bytes of another protocol read as Dask frames
        refuse("it speaks another protocol")
    if not (isinstance(reply, dict) and isinstance(reply.get("workers"), dict)):
        kind = reply.get("type") if isinstance(reply, dict) else type(reply).__name__
        refuse(f"it answered as {str(kind)[:60]!r}")


@contextlib.contextmanager
def dask_executor(address: str, timeout: float | None = None):
    """A ``concurrent.futures.Executor`` on a Dask ``distributed`` scheduler; yields
    ``(executor, n_workers)``."""
    try:
        from distributed import Client
    except ImportError:
        raise ValueError(f"--scheduler {address!r}: needs the optional extra dask "
                         "(pip install 'clebsch[dask]')") from None
    timeout = DASK_CONNECT_TIMEOUT_S if timeout is None else timeout
    _check_scheduler(address, timeout)
    try:
        client = Client(address, timeout=timeout)
    except Exception as exc:  # noqa: BLE001 - it answered the probe, then went away
        raise ValueError(f"--scheduler: {address!r} did not answer as a Dask scheduler "
                         f"within {timeout:g} s ({_one_line(exc)[:200]})") from None
    try:
        n = sum(w.get("nthreads", 1) for w in client.scheduler_info()["workers"].values())
        yield client.get_executor(pure=False), max(1, n)
    finally:
        client.close()


# --------------------------------------------------------------------------- the run


def run_sweep(spec: Spec, out: str | os.PathLike, *, executor: cf.Executor | None = None,
              workers: int | None = None, resume: bool = False,
              progress: Callable[[int, int], None] | None = None,
              min_chunk_steps: int = 20_000) -> Outcome:
    """Run the cells of ``spec`` missing from ``out`` and append their rows to it.

    ``executor``: any ``concurrent.futures.Executor`` (a Dask client's
    ``get_executor()``, say); by default a local process pool of ``workers``.
    ``progress(done, total)`` is called as chunks finish. On ``KeyboardInterrupt`` the
    rows written so far stay and the outcome says ``interrupted``."""
    start = time.perf_counter()
    out = Path(out)
    cells = spec.cells()
    outcome = Outcome(total=len(cells))
    done_before = set()
    if out.exists() and out.stat().st_size:
        if not resume:
            raise ValueError(f"--out: {str(out)!r} exists; pass --resume to add the missing "
                             "cells, or choose another path")
        done_before = {r["hash"] for r in read_rows(out)}
        _drop_partial_line(out)
    todo = [c for c in cells if c["hash"] not in done_before]
    outcome.skipped = len(cells) - len(todo)
    own = executor is None
    n_workers = workers or os.cpu_count() or 1
    if own and todo:
        executor = process_pool(n_workers)
    if progress:
        progress(0, len(todo))
    futures: dict[cf.Future, list[dict]] = {}
    try:
        with open(out, "a") as f:
            try:
                for chunk in chunks(todo, n_workers, min_chunk_steps):
                    futures[executor.submit(run_cells, chunk)] = chunk
                for fut in cf.as_completed(futures):
                    try:
                        rows = fut.result()
                    except Exception as exc:  # noqa: BLE001 - the chunk, not a cell, failed
                        # (its worker died, say): which cell did is unknown, so none is
                        # recorded; they stay missing for --resume
                        outcome.lost += len(futures[fut])
                        outcome.first_error = outcome.first_error or (
                            f"{len(futures[fut])} cells lost with their worker: "
                            f"{_one_line(exc)}")
                        rows = []
                    for row in rows:
                        f.write(json.dumps(row, allow_nan=False) + "\n")
                        f.flush()
                        outcome.done += 1
                        if row["status"] != "ok":
                            outcome.failed += 1
                            outcome.first_error = outcome.first_error or (
                                f"{model_label(row['model'])} {row['method']} dt={row['dt']:g} "
                                f"state {row['state']}: {row['error']}")
                    if progress:
                        progress(outcome.done + outcome.lost, len(todo))
            except KeyboardInterrupt:
                outcome.interrupted = True
                for fut in futures:
                    fut.cancel()
                if not own:
                    executor.shutdown(wait=False)  # a Dask executor cancels what is pending
    finally:
        if own and executor is not None:
            _stop_pool(executor)
        outcome.wall_s = time.perf_counter() - start
    return outcome


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


def _stop_pool(pool: cf.ProcessPoolExecutor):
    pool.shutdown(wait=False, cancel_futures=True)
    for proc in list((getattr(pool, "_processes", None) or {}).values()):
        if proc.is_alive():
            proc.terminate()
    pool.shutdown(wait=True)


# --------------------------------------------------------------------------- report


def _median(values: list[float]) -> float:
    s = sorted(values)
    n = len(s)
    return s[n // 2] if n % 2 else 0.5 * (s[n // 2 - 1] + s[n // 2])


def aggregate(rows: Iterable[dict]) -> list[dict]:
    """One group per (model, duration, method, dt): cells ok and failed, median wall
    time, and per integral the median, lowest and worst ``max_rel_drift`` across the
    initial states. Later rows of a cell replace earlier ones."""
    by_hash = {r["hash"]: r for r in rows}
    groups: dict[tuple, dict] = {}
    for r in by_hash.values():
        key = (model_label(r["model"]), r["duration"], r["method"], r["dt"])
        g = groups.setdefault(key, {"model": key[0], "duration": key[1], "method": key[2],
                                    "dt": key[3], "ok": 0, "failed": 0, "_wall": [],
                                    "_drift": {}})
        if r["status"] != "ok":
            g["failed"] += 1
            continue
        g["ok"] += 1
        g["_wall"].append(r["wall_s"])
        for name, s in r["integrals"].items():
            g["_drift"].setdefault(name, []).append(s["max_rel_drift"])
    out = []
    for key in sorted(groups, key=lambda k: (k[0], k[1], k[2], -k[3])):
        g = groups[key]
        wall, drift = g.pop("_wall"), g.pop("_drift")
        g["wall_s"] = _median(wall) if wall else None
        g["drift"] = {n: {"median": _median(v), "min": min(v), "worst": max(v)}
                      for n, v in drift.items()}
        out.append(g)
    return out


def report_table(groups: list[dict]) -> str:
    names = []
    for g in groups:
        names += [n for n in g["drift"] if n not in names]
    head = f"{'method':<20} {'dt':>9} {'cells':>7} {'wall_s':>9}" + "".join(
        f"  {n + ' med/worst':>23}" for n in names)
    lines = []
    current = None
    for g in groups:
        if (g["model"], g["duration"]) != current:
            current = (g["model"], g["duration"])
            lines += ["" if lines else None, f"model {g['model']}, duration {g['duration']:g} s",
                      head, "-" * len(head)]
            lines = [x for x in lines if x is not None]
        cells = f"{g['ok']}" + (f"+{g['failed']}!" if g["failed"] else "")
        wall = f"{g['wall_s']:.3g}" if g["wall_s"] is not None else "-"
        cols = ""
        for n in names:
            d = g["drift"].get(n)
            cols += f"  {d['median']:>11.2e}/{d['worst']:<11.2e}" if d else f"  {'-':>23}"
        lines.append(f"{g['method']:<20} {g['dt']:>9.3g} {cells:>7} {wall:>9}{cols}")
    lines.append("(drift: max relative drift over the run, median and worst across initial "
                 "states; cells N+k! = k failed)")
    return "\n".join(lines)


def plot_work_precision(groups: list[dict], path: str | os.PathLike):
    """Drift against wall time, one line per method (and model), the spread across
    initial states shaded; one panel per integral. Written atomically."""
    try:
        import matplotlib
    except ImportError:
        raise ValueError("--png: needs matplotlib (pip install 'clebsch[plot]')") from None
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import NullFormatter

    from clebsch.app.output import atomic_path

    names = []
    for g in groups:
        names += [n for n in g["drift"] if n not in names]
    if not names:
        raise ValueError("--report: no finished cells to plot")
    cols = min(3, len(names))
    rows_ = math.ceil(len(names) / cols)
    fig, axes = plt.subplots(rows_, cols, figsize=(5 * cols, 3.8 * rows_), squeeze=False)
    several_models = len({(g["model"], g["duration"]) for g in groups}) > 1
    floor = 1e-17  # exact conservation drawn on the axis, not dropped by the log scale
    for ax, name in zip(axes.flat, names):
        lines: dict[str, list] = {}
        for g in groups:
            if name in g["drift"] and g["wall_s"] is not None:
                label = g["method"] + (f" ({g['model']}, {g['duration']:g} s)"
                                       if several_models else "")
                lines.setdefault(label, []).append(g)
        for label, gs in lines.items():
            gs = sorted(gs, key=lambda g: -g["dt"])  # along the curve: more work per step
            x = [g["wall_s"] for g in gs]
            med = [max(floor, g["drift"][name]["median"]) for g in gs]
            lo = [max(floor, g["drift"][name]["min"]) for g in gs]
            hi = [max(floor, g["drift"][name]["worst"]) for g in gs]
            (line,) = ax.loglog(x, med, marker="o", ms=3, label=label)
            ax.fill_between(x, lo, hi, color=line.get_color(), alpha=0.2, lw=0)
        ax.set_title(name)
        ax.xaxis.set_minor_formatter(NullFormatter())
        ax.set_xlabel("wall time per run [s]")
        ax.set_ylabel("max relative drift")
        ax.grid(True, which="both", alpha=0.3)
    for ax in list(axes.flat)[len(names):]:
        ax.axis("off")
    legend = {}
    for ax in axes.flat:
        for handle, label in zip(*ax.get_legend_handles_labels()):
            legend.setdefault(label, handle)
    handles, labels = list(legend.values()), list(legend)
    fig.legend(handles, labels, loc="lower center", ncol=min(len(labels), 6), fontsize=8)
    fig.suptitle("work-precision: median over initial states (one point per dt), shaded "
                 "from the lowest to the worst")
    fig.tight_layout(rect=(0, 0.06, 1, 1))
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=120)
    plt.close(fig)
