"""Locate the project's data folders (ontology/, trees/, sim_scenes/) in a checkout or an install."""

from __future__ import annotations

import importlib.util
from pathlib import Path

_REPO_ROOT = Path(__file__).resolve().parent.parent


def data_dir(name: str) -> Path:
    """Folder ``name`` (``ontology``, ``trees`` or ``sim_scenes``).

    In a source checkout (or an editable install) it is the top-level folder; in a wheel install the
    same files ship as the ``pbd_bt_data.<name>`` package.
    """
    local = _REPO_ROOT / name
    if local.is_dir():
        return local
    spec = importlib.util.find_spec(f"pbd_bt_data.{name}")
    if spec is not None and spec.submodule_search_locations:
        return Path(list(spec.submodule_search_locations)[0])
    raise FileNotFoundError(f"pbd-bt data folder {name!r} not found (broken install?)")


def package_data(name: str) -> Path:
    """A file shipped inside ``pbd_bt/data/``."""
    return Path(__file__).resolve().parent / "data" / name


def scene_file(scene: "str | Path") -> Path:
    """A scene file: ``scene`` as a path if it exists, else a name in the bundled ``sim_scenes/``
    (``"plant_watering"`` or ``"plant_watering.yaml"``). Raises :class:`pbd_bt.errors.InputError`."""
    from pbd_bt.errors import InputError

    p = Path(scene)
    if p.is_file():
        return p
    folder = data_dir("sim_scenes")
    for cand in (folder / p.name, folder / f"{p.name}.yaml"):
        if cand.is_file():
            return cand
    raise InputError("no such scene file (nor a scene of that name in sim_scenes/)", path=str(scene),
                     expected=f"a scene file or one of {sorted(x.stem for x in folder.glob('*.yaml'))}")
