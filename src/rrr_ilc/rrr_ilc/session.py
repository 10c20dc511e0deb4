"""A folder per identification session (docs/identification.md, "Session folder"). ROS-free.

    folder/
      manifest.json     config, trials (number, folder, status, p file, figures), estimates
      trial_001/        the runner writes trial 1's bag here (trial n runs with p_{n-1})
      p_000.yaml        the initial estimate (optional), p_NNN.yaml the estimate after trial NNN

manifest.json is rewritten atomically (a temporary file in the folder, then os.replace), so
a crash leaves the previous or the new manifest, never a torn one. A session is continued
with ``Session(folder, config).resume()``; a different config is refused, naming the key.
"""
from __future__ import annotations

import datetime
import json
import os
from pathlib import Path

import numpy as np

from rrr_control.computed_torque import save_model_params

FORMAT = 1
MANIFEST = "manifest.json"
#: trial statuses: pending (folder made, not finished), ok (its estimate saved), failed
#: (the trial or its update failed; its estimate is not used)
STATUSES = ("pending", "ok", "failed")


def write_json_atomic(path: Path, doc) -> None:
    """``doc`` as JSON to ``path``: a temporary file in the same folder, flushed to disk,
    then os.replace, so a crash leaves the old or the new file, never a torn one."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    with open(tmp, "w") as f:
        json.dump(doc, f, indent=1)
        f.write("\n")
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


class SessionError(ValueError):
    """A session folder that cannot be used as asked; the message names file and key."""


def _plain(value):
    """JSON-able copy (numpy arrays and numbers, tuples, Paths become lists, floats, str)."""
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, np.ndarray):
        return _plain(value.tolist())
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, Path):
        return str(value)
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    raise SessionError(f"session config: {value!r} ({type(value).__name__}) is not JSON data")


def _differences(old, new, key=""):
    """Dotted keys where two JSON values differ (first few)."""
    if isinstance(old, dict) and isinstance(new, dict):
        out = []
        for k in sorted(set(old) | set(new)):
            sub = f"{key}.{k}" if key else k
            if k not in old or k not in new:
                out.append(sub)
            else:
                out += _differences(old[k], new[k], sub)
        return out
    return [] if old == new else [key or "(config)"]


class Session:
    """One identification session's folder. ``config`` (JSON-able: load, gains, K_r, beta,
    a, trajectory file, ...): for a new folder it is stored; for an existing one it must
    equal the stored one (None: take the stored one)."""

    def __init__(self, folder, config: dict | None = None):
        self.folder = Path(folder)
        self.path = self.folder / MANIFEST
        if self.path.exists():
            try:
                self.manifest = json.loads(self.path.read_text())
            except (OSError, json.JSONDecodeError) as exc:
                raise SessionError(f"{self.path}: not a readable manifest ({exc})") from None
            if not isinstance(self.manifest, dict) or self.manifest.get("format") != FORMAT:
                raise SessionError(f"{self.path}: not a session manifest of format {FORMAT}")
            if config is not None:
                new = _plain(config)
                diff = _differences(self.manifest.get("config"), new)
                if diff:
                    k = diff[0]
                    raise SessionError(
                        f"{self.path}: the session was started with another config: key "
                        f"'{k}' is {self._get(self.manifest.get('config'), k)!r} there, "
                        f"{self._get(new, k)!r} now" + (f" (and {len(diff) - 1} more)"
                                                       if len(diff) > 1 else "")
                        + "; use a new folder or the same config")
        else:
            self.folder.mkdir(parents=True, exist_ok=True)
            self.manifest = {
                "format": FORMAT,
                "created": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
                "config": _plain(config if config is not None else {}),
                "trials": [],
            }
            self._write()

    @staticmethod
    def _get(doc, dotted):
        for part in dotted.split("."):
            if not isinstance(doc, dict) or part not in doc:
                return "<absent>"
            doc = doc[part]
        return doc

    @property
    def config(self) -> dict:
        return self.manifest["config"]

    @property
    def trials(self) -> list[dict]:
        return self.manifest["trials"]

    # ---- manifest ------------------------------------------------------------------------
    def _write(self) -> None:
        write_json_atomic(self.path, self.manifest)

    def _entry(self, n: int, create: bool = True) -> dict | None:
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 0:
            raise SessionError(f"{self.path}: trial number must be an integer >= 0, got {n!r}")
        for t in self.trials:
            if t["n"] == n:
                return t
        if not create:
            return None
        t = {"n": int(n), "folder": f"trial_{n:03d}" if n > 0 else None, "status": "pending",
             "p_file": None, "p": None, "note": "", "figures": []}
        self.trials.append(t)
        self.trials.sort(key=lambda x: x["n"])
        return t

    # ---- trials --------------------------------------------------------------------------
    def trial_dir(self, n: int) -> Path:
        """``trial_NNN/`` of trial n >= 1 (created, and listed as pending if new)."""
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
            raise SessionError(f"{self.path}: trial folders are numbered from 1, got {n!r}")
        t = self._entry(int(n))
        path = self.folder / t["folder"]
        path.mkdir(exist_ok=True)
        self._write()
        return path

    def set_status(self, n: int, status: str, note: str | None = None) -> None:
        """Mark trial n (e.g. ``failed`` with the reason in ``note``)."""
        if status not in STATUSES:
            raise SessionError(f"{self.path}: status must be one of {STATUSES}, got {status!r}")
        t = self._entry(int(n))
        t["status"] = status
        if note is not None:
            t["note"] = note
        self._write()

    def add_figure(self, n: int, path) -> None:
        """List a figure (path relative to the folder if inside it) under trial n."""
        t = self._entry(int(n))
        p = Path(path)
        try:
            p = p.resolve().relative_to(self.folder.resolve())
        except ValueError:
            pass
        if str(p) not in t["figures"]:
            t["figures"].append(str(p))
        self._write()

    def save_estimate(self, n: int, p, regressor, note: str = "") -> Path:
        """p after trial n (n = 0: the initial estimate) to ``p_NNN.yaml`` (save_model_params)
        and to the manifest; trial n becomes ``ok``. Returns the file."""
        p = np.asarray(p, dtype=float)
        if p.shape != (regressor.m,) or not np.all(np.isfinite(p)):
            raise SessionError(f"{self.path}: estimate of trial {n} must be {regressor.m} finite "
                               f"values, got shape {p.shape}")
        t = self._entry(int(n))
        path = self.folder / f"p_{int(n):03d}.yaml"
        save_model_params(path, regressor, p, note)
        t.update(status="ok", p_file=path.name, note=note,
                 p={name: float(v) for name, v in zip(regressor.names, p)})
        self._write()
        return path

    def resume(self, regressor=None) -> tuple[np.ndarray | None, int]:
        """(p of the latest ``ok`` estimate, or None if there is none; the next trial number:
        one after the highest trial listed, whatever its status: a trial number is never
        reused, its folder holds that trial's bag). A trial still ``pending`` was
        interrupted (its bag is partial, it has no estimate): it is marked ``failed`` with
        that note. With ``regressor``, p is in its order and its names must match the
        stored ones."""
        for t in self.trials:
            if t["status"] == "pending" and t["n"] > 0:
                self.set_status(t["n"], "failed", "interrupted: the trial did not finish (its "
                                "bag is partial) and has no estimate; found on resume")
        good = [t for t in self.trials if t["status"] == "ok" and t.get("p")]
        next_n = max([t["n"] for t in self.trials], default=0) + 1
        if not good:
            return None, next_n
        stored = good[-1]["p"]
        if regressor is None:
            return np.array(list(stored.values()), dtype=float), next_n
        if list(stored) != list(regressor.names):
            raise SessionError(f"{self.path}: trial {good[-1]['n']}'s estimate names other base "
                               f"parameters than the regressor's ({list(stored)[:3]}... vs "
                               f"{list(regressor.names)[:3]}...)")
        return np.array([stored[k] for k in regressor.names], dtype=float), next_n
