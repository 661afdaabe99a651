"""The ``.hpomdp`` artefact: a versioned, self-describing zip of the whole hierarchy, packed per
level so that a command reads only what it uses.

Members (every one stored, not deflated)::

    manifest.json              format, versions, sources (named independently of the
                               builder: source_entries), options, the levels (sizes, how many
                               abstract actions, their solver statuses), the bottom's sizes, and
                               the sha256 and size of every other member
    bottom.json                the bottom POMDP's names, discount, variables and values, and
                               the table of its arrays in bottom.bin
    bottom.bin                 those arrays (T, Z, R per action as csr or dense, start,
                               nonexec, state_values), one after the other
    levels/<d>.json            SST level d: node names, parents, neighbours
    levels/<d>.actions.json    internal level d: every abstract action's summary (source,
                               target, row, mean steps, bounds, status, key, the digest of its
                               local POMDP) and where its chunk lies in levels/<d>.aa.bin, with
                               the chunk's sha256
    levels/<d>.aa.bin          one chunk per abstract action: its policy (alpha vectors and
                               their actions, raw)

Why stored members and chunks (docs/hierarchy.md, "The artefact"): a stored member is a byte
range of the file, so the reader maps the file and slices it; one abstract action is one
slice, verified when a run first uses it. Opening costs the central directory and the
manifest — a dozen members, whatever the world's size.

An abstract action's local POMDP is not stored (format 2 stored it, deflated: 90 % of a
10,000-cell artefact, and holding the dense ones until the write took 1.6 GB of the
compile). It is a function of the level below (the bottom POMDP, or the level's model from
its abstract actions' summaries) and of the two nodes: the reader rebuilds it with the
compile's own code and refuses it, one line, unless it matches the ``local`` digest the
compile recorded (:func:`khc.hierarchy.build.local_digest`). So what a policy is used with is
exactly what it was solved for, and nothing in the file is decompressed.

Integrity: the file ends with the sha256 of every byte before it (the zip comment,
:data:`SEAL`), checked before anything else is read; inside, the manifest carries its zip
CRC-32 (checked when it is read); every other member's
sha256 is in the manifest and checked before the member is first used; a level's chunks are
each checked against the sha256 in the level's ``actions.json`` (itself checked whole) before
the chunk is used, so a run pays for what it reads, not for the whole file
(:meth:`Artefact.verify` checks every byte, ``khc inspect --verify``). Same input and seed
give the same bytes: members are sorted, JSON is canonical, zip entries carry a fixed
timestamp, and what describes one compile rather than the hierarchy (wall-clock times, how many
abstract actions were solved or taken from the cache) stays out: it goes to a ``.compile.json``
report beside the artefact. Loading never executes code (no pickle: arrays are raw bytes of a
few plain dtypes) and refuses anything else with a one-line reason
(:class:`khc.errors.InputError`, exit code 2).
"""

from __future__ import annotations

import hashlib
import io
import json
import mmap
import os
import re
import struct
import zipfile
import zlib
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from khc import __version__
from khc.errors import InputError
from khc.fsutil import atomic_write_bytes

FORMAT = "khc-hpomdp"
#: 1: one zip member per array (57,285 for 10,000 cells); 2: packed per level, with every
#: abstract action's local POMDP (deflated); 3: packed per level, policies only (this module)
FORMAT_VERSION = 3
#: the manifest is read whole before anything else (an old, deflated one too)
MAX_MANIFEST_BYTES = 256 << 20
MAX_MANIFEST_RATIO = 200         # a deflated (format 1) manifest may not expand more (zip bomb)
#: dtypes an array may have (raw little-endian bytes; nothing that could hold an object)
DTYPES = ("<f8", "<i8", "<i4", "|b1")
_EPOCH = (1980, 1, 1, 0, 0, 0)
_ALIGN = 8
_MEMBER = re.compile(r"manifest\.json|bottom\.json|bottom\.bin|"
                     r"levels/(0|[1-9][0-9]{0,2})\.(json|actions\.json|aa\.bin)")
_LOCAL_HEADER = struct.Struct("<4s22xHH")
#: The zip comment, the file's last bytes: this prefix, then the sha256 (hex) of every byte of
#: the file before it (format 3)
SEAL = b"khc-sha256:"
_SEAL_SIZE = len(SEAL) + 64


def _json(obj) -> bytes:
    """Canonical JSON, compact (an indented dump goes through json's pure-Python encoder:
    half the write time of a large hierarchy; ``khc inspect`` is the readable view)."""
    return (json.dumps(obj, sort_keys=True, separators=(",", ":"), allow_nan=False)
            + "\n").encode()


def report_path(artefact_path: str | Path) -> str:
    """The compile report beside an artefact (times, solved and cached counts)."""
    return str(artefact_path) + ".compile.json"


def file_sha256(path: str) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def source_entries(sources: list[str]) -> list[dict]:
    """The manifest's record of a world's sources (the world first, then what it imports),
    each with its sha256, named so that the artefact does not depend on where it was built:
    the world by its file name, a module of khc's standard library as ``stdlib:NAME``, any
    other file relative to the world's folder (``/`` between parts)."""
    from khc.resources import stdlib_dir

    if not sources:
        return []
    world = Path(sources[0]).resolve()
    stdlib = stdlib_dir().resolve()
    out = []
    for p in sources:
        path = Path(p).resolve()
        if path.is_relative_to(stdlib):
            name = "stdlib:" + path.relative_to(stdlib).with_suffix("").as_posix()
        elif path == world:
            name = world.name
        else:
            name = Path(os.path.relpath(path, world.parent)).as_posix()
        out.append({"path": name, "sha256": file_sha256(str(path))})
    return out


# ------------------------------------------------------------------------------ raw arrays
class Packer:
    """Arrays laid one after the other (each at a multiple of 8 bytes) with their table:
    name -> ``{"dtype", "shape", "offset"}``; :func:`unpack` reads them back."""

    def __init__(self) -> None:
        self.parts: list[bytes] = []
        self.size = 0
        self.table: dict[str, dict] = {}

    def add(self, name: str, a: np.ndarray) -> None:
        a = np.ascontiguousarray(a)
        if a.dtype.str not in DTYPES:
            a = a.astype(np.float64 if a.dtype.kind == "f" else np.int64)
        self.table[name] = {"dtype": a.dtype.str, "shape": list(a.shape), "offset": self.size}
        data = a.tobytes()
        pad = -len(data) % _ALIGN
        self.parts.append(data + b"\0" * pad)
        self.size += len(data) + pad

    def matrix(self, name: str, m) -> dict:
        """Add one matrix (dense or csr) and return how to find it again (:func:`matrix`)."""
        import scipy.sparse as sp

        if sp.issparse(m):
            m = sp.csr_array(m)
            for part in ("data", "indices", "indptr"):
                self.add(f"{name}.{part}", getattr(m, part))
            return {"csr": name, "shape": list(m.shape)}
        self.add(name, np.asarray(m, dtype=np.float64))
        return {"dense": name}

    def bytes(self) -> bytes:
        return b"".join(self.parts)


def unpack(buf, table: dict, where: str, path: str | None = None) -> dict[str, np.ndarray]:
    """The arrays ``table`` lists in ``buf`` (copied out: writable, and independent of the
    file); :class:`InputError` naming ``where`` (in ``path``) for anything out of place."""
    out = {}
    n = len(buf)
    try:
        if not isinstance(table, dict):
            raise ValueError("no table of its arrays")
        for name, t in table.items():
            dtype, shape, offset = t["dtype"], tuple(t["shape"]), t["offset"]
            if dtype not in DTYPES or not all(isinstance(x, int) and x >= 0 for x in shape) \
                    or not isinstance(offset, int) or offset < 0:
                raise ValueError(f"array {name} is described wrongly")
            count = int(np.prod(shape, dtype=np.int64)) if shape else 1
            size = count * np.dtype(dtype).itemsize
            if offset + size > n:
                raise ValueError(f"array {name} runs past the end")
            out[name] = np.frombuffer(buf, dtype=dtype, count=count, offset=offset
                                      ).reshape(shape).copy()
    except (KeyError, TypeError, ValueError) as exc:
        raise InputError(f"damaged artefact ({where}: {exc})", path=path) from exc
    return out


def matrix(arrays: dict[str, np.ndarray], desc: dict):
    """A matrix :meth:`Packer.matrix` described."""
    import scipy.sparse as sp    # not at the top: khc inspect reads no matrix

    if "csr" in desc:
        name = desc["csr"]
        return sp.csr_array((arrays[f"{name}.data"], arrays[f"{name}.indices"],
                             arrays[f"{name}.indptr"]), shape=tuple(desc["shape"]))
    return arrays[desc["dense"]]


# -------------------------------------------------------------------------------- writing
def _bottom(bottom) -> tuple[bytes, bytes]:
    """``bottom.json`` and ``bottom.bin``."""
    m = bottom.model
    if m.R_obs is not None:
        raise ValueError("a bottom POMDP with observation-dependent rewards has no artefact "
                         "form")
    pack = Packer()
    mats = {which: [pack.matrix(f"{which}.{a}", mat) for a, mat in enumerate(getattr(m, which))]
            for which in ("T", "Z", "R")}
    pack.add("start", m.start)
    pack.add("nonexec", np.asarray(bottom.nonexec, dtype=np.bool_))
    pack.add("state_values", np.asarray(bottom.state_values, dtype=np.int64))
    doc = {"states": list(m.states), "actions": list(m.actions),
           "observations": list(m.observations), "discount": m.discount, "values": m.values,
           "matrices": mats, "arrays": pack.table,
           "variables": list(bottom.variables),
           "variable_values": {v: [x if isinstance(x, str) else int(x) for x in vals]
                               for v, vals in bottom.values.items()}}
    return _json(doc), pack.bytes()


def _chunk(aa) -> tuple[bytes, dict]:
    """One abstract action's chunk, its policy (alpha vectors and their actions, raw), and
    where its parts are within it. Its local POMDP is not stored: a reader rebuilds it from the
    level below, as the compile built it, and checks it against the digest in the level's
    index (docs/hierarchy.md, "The artefact")."""
    policy = Packer()
    policy.add("alphas", np.asarray(aa.alphas, dtype=np.float64))
    policy.add("alpha_actions", np.asarray(aa.alpha_actions, dtype=np.int64))
    data = policy.bytes()
    return data, {"policy": policy.table, "size": len(data),
                  "sha256": hashlib.sha256(data).hexdigest()}


def members_of(h, sources: list[str]) -> tuple[dict[str, bytes], dict]:
    """Every member's bytes and the manifest (without its member table) for hierarchy ``h``."""
    out: dict[str, bytes] = {}
    out["bottom.json"], out["bottom.bin"] = _bottom(h.bottom)
    by_level: dict[int, list] = {}
    for aa in h.actions:
        by_level.setdefault(aa.level, []).append(aa)
    levels = []
    for level in h.sst.levels:
        d = level.depth
        out[f"levels/{d}.json"] = _json({
            "depth": d, "names": list(level.names), "parent": [int(p) for p in level.parent],
            "neighbours": [[int(x) for x in nb] for nb in level.neighbours]})
        entry = {"depth": d, "states": level.size, "abstract_actions": len(by_level.get(d, ()))}
        if d in by_level:
            chunks, summaries, statuses = [], [], {}
            offset = 0
            for aa in by_level[d]:
                data, at = _chunk(aa)
                at["offset"] = offset
                offset += len(data)
                chunks.append(data)
                statuses[aa.status] = statuses.get(aa.status, 0) + 1
                summaries.append({
                    "name": aa.name, "source": aa.source, "target": aa.target,
                    "row": {str(k): v for k, v in sorted(aa.counts.items())},
                    "mean_steps": aa.mean_steps, "lower": aa.lower, "upper": aa.upper,
                    "status": aa.status, "alphas": int(aa.alphas.shape[0]), "key": aa.key,
                    "local": aa.digest, "chunk": at})
            out[f"levels/{d}.actions.json"] = _json({"depth": d, "abstract_actions": summaries})
            out[f"levels/{d}.aa.bin"] = b"".join(chunks)
            entry["solver_status"] = dict(sorted(statuses.items()))
        levels.append(entry)
    m = h.bottom.model
    manifest = {
        "format": FORMAT, "format_version": FORMAT_VERSION, "khc_version": __version__,
        "sources": source_entries(sources),
        "options": asdict(h.options),
        "hierarchy_variable": h.sst.variable,
        "bottom": {"states": m.n_states, "actions": m.n_actions,
                   "observations": m.n_observations},
        "levels": levels,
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
            info.compress_type = zipfile.ZIP_STORED
            info.external_attr = 0o644 << 16
            z.writestr(info, data)
        z.comment = SEAL + b"0" * 64                 # its place: the file's last bytes
    data = bytearray(buf.getvalue())
    data[-64:] = hashlib.sha256(data[:-_SEAL_SIZE]).hexdigest().encode()
    return bytes(data)


def _sealed(data, path: str) -> bool:
    """Whether the file ends with a whole-file digest (the zip comment, :data:`SEAL`), checked
    against everything before it: any other byte changed is refused here, before the zip's
    structure or any member is looked at."""
    if len(data) < _SEAL_SIZE + 22 or data[-_SEAL_SIZE:-64] != SEAL:
        return False
    if hashlib.sha256(memoryview(data)[:-_SEAL_SIZE]).hexdigest().encode() != data[-64:]:
        raise InputError("damaged artefact (its whole-file sha256 does not match: the file "
                         "was changed after khc wrote it)", path=path)
    return True


def write(h, path: str | Path, sources: list[str]) -> bytes:
    members, manifest = members_of(h, sources)
    data = to_bytes(members, manifest)
    atomic_write_bytes(path, data)
    return data


# -------------------------------------------------------------------------------- reading
@dataclass(frozen=True, eq=False, slots=True)
class Artefact:
    """An opened artefact: its manifest (checked) and where each member lies in the mapped
    file. Members are read, and verified, on first use."""

    path: str
    manifest: dict
    #: member name -> (first byte in the file, size)
    places: dict[str, tuple[int, int]]
    data: mmap.mmap | bytes
    #: members whose sha256 was checked (each is checked once)
    _checked: set = field(default_factory=set, init=False, repr=False)

    def _fail(self, reason: str) -> InputError:
        return InputError(f"damaged artefact ({reason})", path=self.path)

    def raw(self, name: str, *, check: bool = True) -> memoryview:
        """Member ``name``'s bytes (a view of the file), its sha256 checked on first use
        (``check=False``: the caller checks the parts it uses, as :meth:`chunk` does)."""
        if name not in self.places:
            raise self._fail(f"member {name} is missing")
        start, size = self.places[name]
        view = memoryview(self.data)[start:start + size]
        if check and name not in self._checked:
            if hashlib.sha256(view).hexdigest() != self.manifest["members"][name]["sha256"]:
                raise self._fail(f"member {name} fails its checksum")
            self._checked.add(name)
        return view

    def json(self, name: str):
        try:
            return json.loads(bytes(self.raw(name)))
        except (ValueError, UnicodeDecodeError) as exc:
            raise self._fail(f"member {name} is not JSON") from exc

    def arrays(self, name: str, table: dict) -> dict[str, np.ndarray]:
        """The arrays ``table`` lists in member ``name``."""
        return unpack(self.raw(name), table, f"member {name}", self.path)

    def chunk(self, name: str, at: dict, label: str) -> dict:
        """One chunk of a packed member, an abstract action's policy arrays, its sha256
        (``at``, from the level's verified index) checked before use."""
        try:
            offset, size = at["offset"], at["size"]
            if not all(isinstance(x, int) and x >= 0 for x in (offset, size)):
                raise ValueError("its place is described wrongly")
        except (KeyError, TypeError, ValueError) as exc:
            raise self._fail(f"{label}: {exc}") from exc
        member = self.raw(name, check=False)
        if offset + size > len(member):
            raise self._fail(f"{label} runs past the end of {name}")
        data = member[offset:offset + size]
        if hashlib.sha256(data).hexdigest() != at.get("sha256"):
            raise self._fail(f"{label} fails its checksum")
        return unpack(data, at.get("policy"), label, self.path)

    def verify(self) -> None:
        """Check every abstract action's chunk (a refusal names the first damaged one), then
        every member whole (what ``khc inspect --verify`` does)."""
        try:
            for entry in self.manifest["levels"]:
                d = entry.get("depth")
                if entry.get("abstract_actions"):
                    doc = self.json(f"levels/{d}.actions.json")
                    for s in doc["abstract_actions"]:
                        self.chunk(f"levels/{d}.aa.bin", s["chunk"],
                                   f"abstract action {s['name']}")
        except (KeyError, TypeError, AttributeError) as exc:
            raise self._fail(f"inconsistent index: {exc}") from exc
        for name in self.places:
            if name != "manifest.json":
                self.raw(name)


def read(path: str | Path) -> Artefact:
    """Open an artefact and check its layout and manifest; :class:`InputError` with a
    one-line reason otherwise. Members are checked when first used (:class:`Artefact`)."""
    path = str(path)
    try:
        with open(path, "rb") as f:
            size = f.seek(0, 2)
            if size < 22:
                raise InputError("not a khc .hpomdp artefact (not a zip file)", path=path)
            data = mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ)
            if data[:2] != b"PK":
                raise InputError("not a khc .hpomdp artefact (not a zip file)", path=path)
            sealed = _sealed(data, path)
            try:
                z = zipfile.ZipFile(f)
                infos = z.infolist()
                manifest = _manifest(z, infos, path)
            except (zipfile.BadZipFile, zipfile.LargeZipFile, OSError, ValueError,
                    EOFError, zlib.error, NotImplementedError) as exc:
                # (zlib: an older, deflated manifest that does not inflate; NotImplementedError:
                # zipfile's answer to a version or method it does not know)
                raise InputError(f"damaged artefact ({exc})", path=path) from exc
            if not sealed:                # (an older format was refused by _manifest)
                raise InputError("damaged artefact (it does not end with its whole-file "
                                 "sha256)", path=path)
    except OSError as exc:
        raise InputError(f"cannot read: {exc.strerror or exc}", path=path) from exc
    problem = manifest_problem(manifest)
    if problem:
        raise InputError(f"damaged artefact (manifest: {problem})", path=path)
    table = manifest.get("members")
    if not isinstance(table, dict) or not all(
            isinstance(m, dict) and isinstance(m.get("size"), int) for m in table.values()):
        raise InputError("damaged artefact (no member table)", path=path)
    if not isinstance(manifest.get("levels"), list):
        raise InputError("damaged artefact (no levels in the manifest)", path=path)
    places = {}
    for info in infos:
        name = info.filename
        if name not in table and name != "manifest.json":
            raise InputError(f"damaged artefact (unexpected member {name})", path=path)
        if info.compress_type != zipfile.ZIP_STORED or info.file_size != info.compress_size:
            raise InputError(f"refusing member {name}: compressed, where this khc writes every "
                             "member stored (a zip bomb?)", path=path)
        start = _data_start(data, info, path)
        if start + info.file_size > size:
            raise InputError(f"damaged artefact (member {name} runs past the end)", path=path)
        if name != "manifest.json" and info.file_size != table[name]["size"]:
            raise InputError(f"damaged artefact (member {name} has the wrong size)", path=path)
        places[name] = (start, info.file_size)
    missing = sorted(set(table) - set(places))
    if missing:
        raise InputError(f"damaged artefact (member {missing[0]} is missing)", path=path)
    return Artefact(path, manifest, places, data)


def _manifest(z: zipfile.ZipFile, infos: list[zipfile.ZipInfo], path: str) -> dict:
    """The manifest, after the checks that need no member's content: names, duplicates, the
    format and its version (an older artefact is refused before its layout is looked at)."""
    names = {i.filename for i in infos}
    if len(names) != len(infos):
        raise InputError("damaged artefact (a member appears twice)", path=path)
    if "manifest.json" not in names:
        raise InputError("not a khc .hpomdp artefact (no manifest.json)", path=path)
    info = z.getinfo("manifest.json")
    if info.file_size > MAX_MANIFEST_BYTES or \
            info.file_size > MAX_MANIFEST_RATIO * max(info.compress_size, 1) + 65536:
        raise InputError(f"refusing manifest.json: it would expand to {info.file_size:,} bytes "
                         "(a zip bomb?)", path=path)
    with z.open(info) as f:               # checks the zip CRC-32 at the end
        raw = f.read(MAX_MANIFEST_BYTES + 1)
    if len(raw) > MAX_MANIFEST_BYTES:
        raise InputError("refusing manifest.json: larger than declared", path=path)
    try:
        manifest = json.loads(raw)
    except (ValueError, UnicodeDecodeError) as exc:
        raise InputError("damaged artefact (manifest.json is not JSON)", path=path) from exc
    if not isinstance(manifest, dict) or manifest.get("format") != FORMAT:
        raise InputError("not a khc .hpomdp artefact (foreign manifest)", path=path)
    version = manifest.get("format_version")
    if not isinstance(version, int):
        raise InputError("damaged artefact (no format version)", path=path)
    if version > FORMAT_VERSION:
        raise InputError(f"written by a newer khc (format {version}; this khc reads format "
                         f"{FORMAT_VERSION}): upgrade khc", path=path)
    if version < FORMAT_VERSION:
        raise InputError(f"written by an older khc (format {version}; this khc reads format "
                         f"{FORMAT_VERSION}): recompile the world with this khc", path=path)
    odd = sorted(n for n in names if not _MEMBER.fullmatch(n))
    if odd:
        raise InputError(f"damaged artefact (unexpected member {odd[0]})", path=path)
    return manifest


#: The manifest's fields and what each holds (format 3): anything else is refused.
_INT, _STR = "an integer", "a string"
_LEVEL_FIELDS = {"depth": _INT, "states": _INT, "abstract_actions": _INT,
                 "solver_status": "an object of counts"}


def _is(value, kind: str) -> bool:
    if kind == _INT:
        return type(value) is int and value >= 0
    if kind == _STR:
        return isinstance(value, str)
    if kind == "an object of counts":
        return isinstance(value, dict) and all(type(v) is int and v >= 0
                                               for v in value.values())
    raise AssertionError(kind)


#: what an artefact written before an option existed was compiled with: its manifest lacks it
OPTIONS_BEFORE = {"slip_delay": None, "nonexec_wait": False, "start_spread": 0.0}


def manifest_problem(m: dict) -> str | None:
    """What is wrong with a (format 3) manifest's fields, in words, or ``None``: every field
    known, of its type (the options those of :class:`khc.hierarchy.options.Options`), the
    levels numbered from the root. The values' meaning is checked where they are used."""
    from dataclasses import fields

    from khc.hierarchy.options import Options, slip_delay_problem, start_spread_problem

    top = {"format": _STR, "format_version": _INT, "khc_version": _STR, "sources": "a list",
           "options": "an object", "hierarchy_variable": _STR, "bottom": "an object",
           "levels": "a list", "members": "an object"}
    for key in m:
        if key not in top:
            return f"unknown field {key!r}"
    for key, kind in top.items():
        value = m.get(key)
        ok = isinstance(value, list) if kind == "a list" else \
            isinstance(value, dict) if kind == "an object" else _is(value, kind)
        if not ok:
            return f"{key} is not {kind}"
    for src in m["sources"]:
        if not isinstance(src, dict) or set(src) != {"path", "sha256"} or \
                not all(isinstance(v, str) for v in src.values()):
            return "a source is not a path and a sha256"
    known = {f.name: f.default for f in fields(Options)}
    for key, value in m["options"].items():
        if key not in known:
            return f"unknown option {key!r}"
        if key == "slip_delay":                      # a number of steps, or None (paper)
            if slip_delay_problem(value):
                return f"option {key} is {value!r}, not a number of steps at least 0"
            continue
        if key == "start_spread" and start_spread_problem(value):
            return f"option {key} is {value!r}, not a share at least 0 and below 1"
        default = known[key]
        want = (int, type(None)) if default is None else \
            (int, float) if type(default) is float else type(default)
        if not isinstance(value, want) or (type(default) is not bool and type(value) is bool):
            return f"option {key} is {type(value).__name__}, not {type(default).__name__}"
    if set(m["bottom"]) != {"states", "actions", "observations"} or \
            not all(_is(v, _INT) for v in m["bottom"].values()):
        return "bottom is not its states', actions' and observations' counts"
    for d, entry in enumerate(m["levels"]):
        if not isinstance(entry, dict):
            return f"level {d} is not an object"
        for key, value in entry.items():
            if key not in _LEVEL_FIELDS:
                return f"unknown field {key!r} in level {d}"
            if not _is(value, _LEVEL_FIELDS[key]):
                return f"level {d}'s {key} is not {_LEVEL_FIELDS[key]}"
        if entry.get("depth") != d or "states" not in entry or "abstract_actions" not in entry:
            return f"level {d} is not described as level {d}"
    return None


def _data_start(data, info: zipfile.ZipInfo, path: str) -> int:
    """Where a stored member's bytes begin: after its local header (which must name it)."""
    at = info.header_offset
    try:
        sig, n_name, n_extra = _LOCAL_HEADER.unpack_from(data, at)
    except struct.error as exc:
        raise InputError(f"damaged artefact (member {info.filename}: no local header)",
                         path=path) from exc
    name = data[at + 30:at + 30 + n_name]
    if sig != b"PK\x03\x04" or name != info.filename.encode("utf-8"):
        raise InputError(f"damaged artefact (member {info.filename}: bad local header)",
                         path=path)
    return at + 30 + n_name + n_extra
