"""The ``.hpomdp`` artefact: a versioned, self-describing zip of the whole hierarchy.

Members::

    manifest.json             format, versions, source hashes, options, SST, abstract actions,
                              statistics, and the sha256 and size of every other member
    bottom.pomdp              the bottom POMDP (Cassandra format, lossless)
    bottom/nonexec.npy        (A, S) bool: the action is not executable in the state
    bottom/state_values.npy   (S, n_vars) value indices of every state
    levels/<d>.json           SST level d: node names, parents, neighbours; for an internal
                              level its model (each abstract action's source and row)
    aa/<n>.json               abstract action n's local POMDP: names and index tables
    aa/<n>.T.npy, .Z.npy, .R.npy   its matrices (A, S, S), (A, S, O), (A, S, S)
    aa/<n>.alphas.npy         its policy's alpha vectors; aa/<n>.actions.npy their actions

Same input and seed give the same bytes: members are sorted, JSON is canonical, zip entries
carry a fixed timestamp, and what describes one compile rather than the hierarchy (wall-clock
times, how many abstract actions were solved or taken from the cache) stays out: it goes to a
``.compile.json`` report beside the artefact. Loading never executes code (no pickle: ``allow_pickle=False``), checks
the format and version, every member's size and checksum, and refuses anything else with a
one-line reason (:class:`khc.errors.InputError`, exit code 2).
"""

from __future__ import annotations

import hashlib
import io
import json
import zipfile
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from khc import __version__
from khc.errors import InputError
from khc.fsutil import atomic_write_bytes

FORMAT = "khc-hpomdp"
FORMAT_VERSION = 1
MAX_MEMBER_BYTES = 1 << 30       # 1 GiB uncompressed per member
MAX_TOTAL_BYTES = 4 << 30        # 4 GiB uncompressed in all
MAX_RATIO = 200                  # a member may not expand more than this (zip bombs)
_EPOCH = (1980, 1, 1, 0, 0, 0)
#: Members stored without compression: alpha vectors are float64 values that deflate to 70 %
#: of their size at half the cost of compressing every other member (2x2x2 at sigma 1.0:
#: 14 of 28 ms for 1.1 of 4.8 MB); the matrices, mostly zeros, deflate to 5 %.
STORED_SUFFIXES = (".alphas.npy",)


def _npy(a: np.ndarray) -> bytes:
    buf = io.BytesIO()
    np.lib.format.write_array(buf, np.ascontiguousarray(a), allow_pickle=False)
    return buf.getvalue()


def _json(obj) -> bytes:
    """Canonical JSON, compact (an indented dump goes through json's pure-Python encoder:
    half the write time of a large hierarchy; ``khc inspect`` is the readable view)."""
    return (json.dumps(obj, sort_keys=True, separators=(",", ":"), allow_nan=False)
            + "\n").encode()


def file_sha256(path: str) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def members_of(h, sources: list[str]) -> tuple[dict[str, bytes], dict]:
    """Every member's bytes and the manifest (without its member table) for hierarchy ``h``."""
    from khc.pomdp import cassandra

    out: dict[str, bytes] = {}
    bottom = h.bottom
    out["bottom.pomdp"] = cassandra.dumps(bottom.model).encode()
    out["bottom/nonexec.npy"] = _npy(bottom.nonexec.astype(np.bool_))
    out["bottom/state_values.npy"] = _npy(bottom.state_values.astype(np.int64))
    by_level: dict[int, list] = {}
    for n, aa in enumerate(h.actions):
        by_level.setdefault(aa.level, []).append(n)
    for level in h.sst.levels:
        doc = {"depth": level.depth, "names": list(level.names),
               "parent": [int(p) for p in level.parent],
               "neighbours": [[int(x) for x in nb] for nb in level.neighbours]}
        if level.depth in by_level:
            doc["abstract_actions"] = by_level[level.depth]
        out[f"levels/{level.depth}.json"] = _json(doc)
    aas = []
    for n, aa in enumerate(h.actions):
        loc = aa.local
        lm = loc.model
        out[f"aa/{n}.T.npy"] = _npy(lm.stack("T"))
        out[f"aa/{n}.Z.npy"] = _npy(lm.stack("Z"))
        out[f"aa/{n}.R.npy"] = _npy(lm.stack("R"))
        out[f"aa/{n}.json"] = _json({
            "state_names": list(lm.states), "action_names": list(lm.actions),
            "observation_names": list(lm.observations), "discount": lm.discount,
            "start": [float(x) for x in lm.start],
            "states": [int(s) for s in loc.states], "n_children": loc.n_children,
            "actions": [int(a) for a in loc.actions],
            "observations": [int(o) for o in loc.observations],
            "goal": [int(g) for g in loc.goal]})
        out[f"aa/{n}.alphas.npy"] = _npy(aa.alphas)
        out[f"aa/{n}.actions.npy"] = _npy(aa.alpha_actions)
        aas.append({"name": aa.name, "level": aa.level, "source": aa.source,
                    "target": aa.target, "row": {str(k): v for k, v in sorted(aa.counts.items())},
                    "mean_steps": aa.mean_steps, "lower": aa.lower, "upper": aa.upper,
                    "status": aa.status, "alphas": int(aa.alphas.shape[0]), "key": aa.key})
    manifest = {
        "format": FORMAT, "format_version": FORMAT_VERSION, "khc_version": __version__,
        "sources": [{"path": p, "sha256": file_sha256(p)} for p in sources],
        "options": asdict(h.options),
        "hierarchy_variable": h.sst.variable,
        "variables": list(bottom.variables),
        "values": {v: [x if isinstance(x, str) else int(x) for x in vals]
                   for v, vals in bottom.values.items()},
        "levels": [{"depth": lvl.depth, "states": lvl.size} for lvl in h.sst.levels],
        "abstract_actions": aas,
    }
    return out, manifest


def to_bytes(members: dict[str, bytes], manifest: dict) -> bytes:
    manifest = dict(manifest)
    manifest["members"] = {name: {"sha256": hashlib.sha256(data).hexdigest(), "size": len(data)}
                           for name, data in sorted(members.items())}
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as z:
        for name, data in [("manifest.json", _json(manifest)), *sorted(members.items())]:
            info = zipfile.ZipInfo(name, date_time=_EPOCH)
            info.compress_type = zipfile.ZIP_STORED if name.endswith(STORED_SUFFIXES) \
                else zipfile.ZIP_DEFLATED
            info.external_attr = 0o644 << 16
            z.writestr(info, data, compresslevel=1)
    return buf.getvalue()


def write(h, path: str | Path, sources: list[str]) -> bytes:
    members, manifest = members_of(h, sources)
    data = to_bytes(members, manifest)
    atomic_write_bytes(path, data)
    return data


# ---------------------------------------------------------------------------------- loading
@dataclass(frozen=True, eq=False, slots=True)
class Artefact:
    """A verified artefact: the manifest and the raw members (parsed on demand)."""

    path: str
    manifest: dict
    members: dict[str, bytes]

    def json(self, name: str):
        try:
            return json.loads(self.members[name])
        except (KeyError, ValueError) as exc:
            raise InputError(f"member {name} is missing or not JSON", path=self.path) from exc

    def array(self, name: str) -> np.ndarray:
        try:
            return np.lib.format.read_array(io.BytesIO(self.members[name]), allow_pickle=False)
        except (KeyError, ValueError, OSError) as exc:
            raise InputError(f"member {name} is missing or not an array", path=self.path) from exc

    def pomdp(self, name: str):
        from khc.pomdp import cassandra

        try:
            text = self.members[name].decode("utf-8")
        except (KeyError, UnicodeDecodeError) as exc:
            raise InputError(f"member {name} is missing or not text", path=self.path) from exc
        return cassandra.loads(text, source=f"{self.path}:{name}")


def read(path: str | Path) -> Artefact:
    """Open and verify an artefact; :class:`InputError` with a one-line reason otherwise."""
    path = str(path)
    try:
        raw = Path(path).read_bytes()
    except OSError as exc:
        raise InputError(f"cannot read: {exc.strerror or exc}", path=path) from exc
    if not raw.startswith(b"PK"):
        raise InputError("not a khc .hpomdp artefact (not a zip file)", path=path)
    try:
        z = zipfile.ZipFile(io.BytesIO(raw))
        infos = z.infolist()
    except (zipfile.BadZipFile, OSError, ValueError) as exc:
        raise InputError(f"damaged artefact ({exc})", path=path) from exc
    names = [i.filename for i in infos]
    if len(set(names)) != len(names):
        raise InputError("damaged artefact (a member appears twice)", path=path)
    total = 0
    for info in infos:
        if info.file_size > MAX_MEMBER_BYTES or \
                info.file_size > MAX_RATIO * max(info.compress_size, 1) + 65536:
            raise InputError(f"refusing member {info.filename}: it would expand to "
                             f"{info.file_size:,} bytes (a zip bomb?)", path=path)
        total += info.file_size
        if total > MAX_TOTAL_BYTES:
            raise InputError("refusing an artefact that expands to more than 4 GiB", path=path)
    if "manifest.json" not in names:
        raise InputError("not a khc .hpomdp artefact (no manifest.json)", path=path)
    try:
        manifest = json.loads(_read_member(z, "manifest.json", path))
    except ValueError as exc:
        raise InputError("damaged artefact (manifest.json is not JSON)", path=path) from exc
    if not isinstance(manifest, dict) or manifest.get("format") != FORMAT:
        raise InputError("not a khc .hpomdp artefact (foreign manifest)", path=path)
    version = manifest.get("format_version")
    if not isinstance(version, int):
        raise InputError("damaged artefact (no format version)", path=path)
    if version > FORMAT_VERSION:
        raise InputError(f"written by a newer khc (format {version}; this khc reads up to "
                         f"{FORMAT_VERSION}): upgrade khc", path=path)
    table = manifest.get("members")
    if not isinstance(table, dict):
        raise InputError("damaged artefact (no member table)", path=path)
    members: dict[str, bytes] = {}
    for name, meta in table.items():
        if name not in names:
            raise InputError(f"damaged artefact (member {name} is missing)", path=path)
        data = _read_member(z, name, path)
        if len(data) != meta.get("size") or hashlib.sha256(data).hexdigest() != meta.get("sha256"):
            raise InputError(f"damaged artefact (member {name} fails its checksum)", path=path)
        members[name] = data
    extra = set(names) - set(table) - {"manifest.json"}
    if extra:
        raise InputError(f"damaged artefact (unexpected member {sorted(extra)[0]})", path=path)
    return Artefact(path, manifest, members)


def _read_member(z: zipfile.ZipFile, name: str, path: str) -> bytes:
    try:
        with z.open(name) as f:
            data = f.read(MAX_MEMBER_BYTES + 1)
    except (zipfile.BadZipFile, OSError, ValueError, EOFError) as exc:
        raise InputError(f"damaged artefact (member {name}: {exc})", path=path) from exc
    if len(data) > MAX_MEMBER_BYTES:
        raise InputError(f"refusing member {name}: larger than declared", path=path)
    return data
