"""Every record the rig keeps on disk, as pydantic models, and the one module that writes
and reads them (format: docs/session-format.md; JSON schemas: docs/schemas/).

- ``SessionRecord``: ``session.json`` (config snapshot, plan or script, status and why).
- ``FrameRecord`` / ``WandFrameRecord``: one line of ``frames.jsonl`` per frame or pair.
- ``SelfcalResult``: ``calibration.json``, a calibrated camera that loads and saves.
- ``WandResult``: ``wand_calibration.json``, a calibrated camera pair.

A session directory is never inconsistent: ``session.json`` is rewritten atomically, a frame
line is appended (and fsynced) only after its image is durable, and ``verify_image`` is the
one check that a recorded image still exists and matches its sha256.
"""

from __future__ import annotations

import contextlib
import datetime as dt
import fcntl
import json
import os
from collections.abc import Iterator
from collections.abc import Set as AbstractSet
from pathlib import Path
from typing import Annotated, Any, Literal, TypeVar

import numpy as np
from pydantic import AfterValidator, BaseModel, ConfigDict, Field, ValidationError, model_validator

from calib import PARAMETER_NAMES, SelfcalMethod, WandMethod
from calib.camera import OPENCV_COEFFICIENT_NAMES, CameraModel
from rig.devices.models import StageGeometryConfig
from rig.errors import RigError
from rig.plan import Plan
from rig.reading import read_text
from rig.storage import append_line_durably, sha256_of, write_json_atomic, write_model_atomic
from rig.version import __version__

SCHEMA_VERSION: Literal[1] = 1  # of a record no version has changed yet
# session.json 2: a wand frame's views as a list (frames.jsonl); 1 held a pair as left_* and right_*.
SESSION_VERSION: Literal[2] = 2
SESSION_VERSIONS_READ = (1, 2)
# wand_calibration.json 2: cameras[i]; 1 held K_left, K_right and the right camera's R, T_mm.
WAND_RESULT_VERSION: Literal[2] = 2
# calibration.json 2: std_statistical and std_total; 1 held the statistical 1-sigma as std.
SELFCAL_RESULT_VERSION: Literal[2] = 2
Status = Literal["running", "complete", "interrupted", "failed"]
# The statuses a session can be resumed from ("running": its process was killed).
RESUMABLE = ("interrupted", "failed", "running")
CALIBRATE_COMMAND = {"selfcal": "rig calibrate SESSION", "wand": "rig wand calibrate SESSION"}
Matrix = list[list[float]]


def _shaped(rows: int | None, columns: int | None) -> AfterValidator:
    """A matrix of ``rows`` x ``columns`` (None: as many as it has rows, a square one)."""

    def check(matrix: list[list[float]]) -> list[list[float]]:
        wanted_rows = len(matrix) if rows is None else rows
        wanted_columns = wanted_rows if columns is None else columns
        if len(matrix) != wanted_rows or any(len(row) != wanted_columns for row in matrix):
            raise ValueError(f"must be a {wanted_rows} x {wanted_columns} matrix, got rows of {[len(row) for row in matrix]}")
        return matrix

    return AfterValidator(check)


Matrix3x3 = Annotated[Matrix, _shaped(3, 3)]
SquareMatrix = Annotated[Matrix, _shaped(None, None)]
RecordT = TypeVar("RecordT", bound="Record")


# What json.loads raises for text that is not JSON it can hold: a syntax error, an integer
# past Python's 4300-digit limit (a ValueError), nesting deeper than the interpreter's stack.
NOT_JSON = (ValueError, RecursionError)


class SessionError(RigError):
    """A session that cannot be created, resumed or read, with the reason and the fix."""


def now() -> str:
    return dt.datetime.now(dt.timezone.utc).isoformat(timespec="milliseconds")


class Record(BaseModel):
    model_config = ConfigDict(extra="forbid")

    def save(self, path: str | os.PathLike[str]) -> None:
        write_model_atomic(path, self)

    @classmethod
    def load(cls: type[RecordT], path: str | os.PathLike[str]) -> RecordT:
        """Read and validate ``path``; SessionError names the file and the first problem."""
        path = Path(path)
        text = read_text(path, SessionError)
        try:
            return cls.model_validate_json(text)
        except ValidationError as error:
            raise invalid_record(path, cls, error) from None


def invalid_record(path: Path, model: type[BaseModel], error: ValidationError) -> SessionError:
    """The one line for a file that is not the record it should be: its first problem."""
    first = error.errors()[0]
    where = ".".join(str(p) for p in first["loc"]) or "(top level)"
    return SessionError(f"{path} is not a valid {model.__name__} ({where}: {first['msg']})")


class VersionedRecord(Record):
    """A record that is a file of its own: which format, which software, when."""

    schema_version: int = SCHEMA_VERSION
    software_version: str = __version__
    created: str = Field(default_factory=now)


# -- sessions ----------------------------------------------------------------------------


class SessionRecord(VersionedRecord):
    """``session.json``; one of version 1 reads as version 2 (only its wand frame lines
    differ, and they read as they are) and is rewritten as one."""

    schema_version: Literal[2] = SESSION_VERSION

    @model_validator(mode="before")
    @classmethod
    def _from_version_1(cls, data: Any) -> Any:
        if isinstance(data, dict) and data.get("schema_version") == 1:
            return {**data, "schema_version": SESSION_VERSION}
        return data

    updated: str = Field(default_factory=now)
    kind: Literal["selfcal", "wand"] = "selfcal"
    dry_run: bool
    config: dict[str, Any] | None = Field(None, description="snapshot of the rig config the session ran with")
    hardware_digest: str | None = Field(None, description="sha256 of the stage, camera and fake sections (resume checks it)")
    plan: Plan | None = None
    script: dict[str, Any] | None = None
    frames_planned: int | None = None
    bar_length_mm: float | None = Field(None, gt=0, allow_inf_nan=False, description="wand sessions: |AC| of the wand")
    seed: int | None = Field(None, description="wand sessions: the simulated rig's seed")
    stage_identity: str | None = Field(
        None, description="what the stage controller says it is (version, serial numbers); a resume must find the same"
    )
    status: Status = "running"
    reason: str | None = None


class DeviceFrame(Record):
    """What the camera itself says of a frame (a GenICam camera): its own clock and counter,
    and the settings the frame was exposed with."""

    timestamp_ns: int = Field(description="the device's timestamp of the frame, ns on its own clock")
    frame_id: int
    exposure_us: float | None = None
    gain_db: float | None = None
    pixel_format: str | None = None
    trigger: str | None = None


class FrameRecord(Record):
    """One self-calibration (or scripted) frame: a line of ``frames.jsonl``."""

    index: int
    step: int
    group: int | None
    role: Literal["base", "move", "extra"]
    move: int | None
    commanded_mm: list[float]
    readback_mm: list[float]
    camera_id: str | None
    timestamp: float = Field(description="host monotonic clock when the frame arrived, s")
    image: str
    sha256: str | None = Field(None, description="of the PNG file; filled in once the image is durable")
    device: DeviceFrame | None = Field(None, description="what a camera with its own clock says of the frame")


class WandView(Record):
    """One camera's frame of a wand frame."""

    image: str
    sha256: str
    timestamp_s: float | None = Field(None, description="host monotonic clock when this camera's frame arrived, s")
    offset_ms: float | None = Field(None, description="this camera's exposure (or arrival) less camera 0's, ms")


class WandFrameRecord(Record):
    """One frame of a wand session, a view per camera (``views[i]`` is camera i's): a line of
    ``frames.jsonl``."""

    index: int
    role: Literal["wand"] = "wand"
    views: list[WandView] = Field(min_length=2)
    skew_timebase: Literal["device", "host"] | None = Field(
        None, description="device: from the cameras' timestamps on the host's clock; host: from the arrival times"
    )

    @model_validator(mode="before")
    @classmethod
    def _from_a_pair(cls, data: Any) -> Any:
        """A version-1 line (left_* and right_* fields) as the two views it is."""
        if not isinstance(data, dict) or "views" in data or "left_image" not in data:
            return data
        old = dict(data)
        skew = old.pop("skew_ms", None)
        views = [
            {
                "image": old.pop(f"{side}_image", None),
                "sha256": old.pop(f"{side}_sha256", None),
                "timestamp_s": old.pop(f"{side}_timestamp_s", None),
                "offset_ms": offset,
            }
            for side, offset in (("left", None if skew is None else 0.0), ("right", skew))
        ]
        return {**old, "views": views}

    @property
    def skew_ms(self) -> float | None:
        """How far apart the views were exposed (or arrived): the latest less the earliest."""
        offsets = [view.offset_ms for view in self.views]
        if any(offset is None for offset in offsets):
            return None
        known = [0.0, *(offset for offset in offsets if offset is not None)]
        return max(known) - min(known)


LOCK_FILE = "session.lock"


def index_gaps(indices: list[int]) -> tuple[list[int], list[int]] | None:
    """(duplicated, missing) when ``indices`` are not 0..N-1 once each in order, else None."""
    if indices == list(range(len(indices))):
        return None
    duplicated = sorted({i for i in indices if indices.count(i) > 1})
    return duplicated, sorted(set(range(max(indices, default=-1) + 1)) - set(indices))


def require_each_index_once(session: SessionDirectory, indices: list[int], unit: str, remedy: str) -> None:
    """SessionError, naming what is duplicated and missing, unless frames.jsonl records the
    ``unit`` (frames, frame pairs) 0 to N-1 once each in order; ``remedy`` says what to do."""
    gaps = index_gaps(indices)
    if gaps is not None:
        duplicated, missing = gaps
        raise SessionError(
            f"{session.root}: frames.jsonl does not record {unit} 0 to {len(indices) - 1} once each in order"
            f" (duplicated: {duplicated or 'none'}, missing: {missing or 'none'}); {remedy}"
        )


def require_no_unnamed_images(session: SessionDirectory, named: set[str], in_flight: AbstractSet[str] = frozenset()) -> None:
    """SessionError when images/ holds a PNG outside ``named`` (session-relative paths) other
    than those ``in_flight`` (the next frame's, which a kill between image and record leaves):
    a resume would write over what no record accounts for."""
    stray = sorted(str(p.relative_to(session.root)) for p in session.images.glob("*.png") if str(p.relative_to(session.root)) not in named)
    if set(stray) - in_flight:
        raise SessionError(
            f"{session.root}: images/ holds {len(stray)} image(s) no record names ({', '.join(stray[:3])}"
            f"{', ...' if len(stray) > 3 else ''}); resuming would write over them"
        )


class SessionDirectory:
    """A session on disk: ``session.json``, ``frames.jsonl``, ``images/``, ``session.log``
    (and ``session.lock`` while a process acquires it)."""

    def __init__(self, root: str | os.PathLike[str]) -> None:
        self.root = Path(root)
        self.session_json = self.root / "session.json"
        self.frames_jsonl = self.root / "frames.jsonl"
        self.images = self.root / "images"
        self.log = self.root / "session.log"

    @contextlib.contextmanager
    def owned(self) -> Iterator[None]:
        """Hold the session for this process while it acquires: another acquisition or resume
        of it, from any process, is refused meanwhile. The lock (``session.lock``, flock) ends
        with the process however it ends, so a session whose owner was killed can resume."""
        handle = (self.root / LOCK_FILE).open("a+", encoding="utf-8")
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            handle.seek(0)
            owner = handle.read().strip() or "another process"
            handle.close()
            raise SessionError(
                f"{self.root} is being acquired by {owner}; wait for it to finish or stop it (Ctrl-C) before resuming"
            ) from None
        try:
            handle.seek(0)
            handle.truncate()
            handle.write(f"process {os.getpid()}")
            handle.flush()
            yield
        finally:
            handle.close()

    def create(self, record: SessionRecord, resume_hint: str = "") -> SessionRecord:
        """Make a new session here (refusing a non-empty directory): the images folder, an
        empty frames.jsonl and ``record`` as session.json."""
        if self.root.exists() and not self._only_an_unfinished_creation():
            held = self._status_held()
            if held == "complete":
                raise SessionError(f"{self.root} holds a complete session; choose a new --out")
            # Only a session that can go on is offered the resume.
            offered = resume_hint if held is not None else ""
            raise SessionError(f"{self.root} exists and is not empty; choose a new --out{offered}")
        self.images.mkdir(parents=True, exist_ok=True)
        self.frames_jsonl.touch()
        # session.json last: until it is in place the directory is not a session, and a
        # creation cut short (a kill, a power cut) can simply be started again.
        for leftover in self.root.glob(".session.json.*.tmp"):
            leftover.unlink()
        record.save(self.session_json)
        return record

    def _status_held(self) -> str | None:
        """The status of the session this folder holds, None when it holds none."""
        if not self.session_json.exists():
            return None
        try:
            return self.read().status
        except SessionError:
            return None

    def _only_an_unfinished_creation(self) -> bool:
        """Whether the directory holds nothing, or only what a creation cut short leaves (an
        empty images folder, an empty frames.jsonl, session.json's temporary file)."""
        for entry in self.root.iterdir():
            if entry == self.images and entry.is_dir() and not any(entry.iterdir()):
                continue
            if entry == self.frames_jsonl and entry.is_file() and entry.stat().st_size == 0:
                continue
            if entry.name.startswith(".session.json.") and entry.name.endswith(".tmp"):
                continue
            return False
        return True

    def read(self) -> SessionRecord:
        if not self.session_json.exists():
            unfinished = self.root.is_dir() and self._only_an_unfinished_creation() and any(self.root.iterdir())
            hint = "its creation was cut short: start it again without --resume" if unfinished else "check the path"
            raise SessionError(f"{self.root} is not a session (no session.json); {hint}")
        try:
            data = json.loads(read_text(self.session_json, SessionError))
        except NOT_JSON as error:
            raise SessionError(f"{self.session_json} is not valid JSON ({error})") from None
        if not isinstance(data, dict):
            raise SessionError(f"{self.session_json} is not a session record (a JSON object); the session is damaged")
        if data.get("schema_version") not in SESSION_VERSIONS_READ:
            raise SessionError(f"{self.root}: session format {data.get('schema_version')} is not supported by this version")
        try:
            return SessionRecord.model_validate(data)
        except ValidationError as error:
            raise invalid_record(self.session_json, SessionRecord, error) from None

    def read_complete(self, kind: Literal["selfcal", "wand"]) -> SessionRecord:
        """session.json of a complete session of ``kind``; SessionError saying what to do otherwise."""
        data = self.read()
        if data.kind != kind:
            raise SessionError(
                f"{self.root} is a {data.kind} session, not a {kind} one; calibrate it with {CALIBRATE_COMMAND[data.kind]!r}"
            )
        if data.status != "complete":
            command = "rig wand acquire" if data.kind == "wand" else "rig acquire" if data.plan is not None else "rig run"
            raise SessionError(f"{self.root} is {data.status}, not complete; finish it with '{command} --resume --out {self.root}'")
        return data

    def update(self, **fields: Any) -> SessionRecord:
        record = self.read().model_copy(update={**fields, "updated": now()})
        SessionRecord.model_validate(record.model_dump())  # an update must keep the record valid
        record.save(self.session_json)
        return record

    def append(self, record: FrameRecord | WandFrameRecord) -> None:
        append_line_durably(self.frames_jsonl, record.model_dump_json())

    def _lines(self) -> list[tuple[int, dict[str, Any]]]:
        if not self.frames_jsonl.exists():
            return []
        text = self.frames_jsonl.read_text(errors="replace")
        lines = []
        numbered = [(n, line) for n, line in enumerate(text.splitlines(), start=1) if line.strip()]
        for position, (number, line) in enumerate(numbered):
            try:
                lines.append((number, json.loads(line)))
            except NOT_JSON:
                if position == len(numbered) - 1 and not text.endswith("\n"):
                    raise SessionError(
                        f"{self.frames_jsonl} ends in a torn record (line {number}, written when the rig stopped or lost"
                        f" power); 'rig session repair {self.root}' drops it and its image, saying what it drops"
                    ) from None
                raise SessionError(f"{self.frames_jsonl} line {number} is damaged; the session cannot be trusted") from None
        return lines

    def torn_tail(self) -> str | None:
        """The final line of frames.jsonl when a write was cut short (no newline, not JSON), else None."""
        if not self.frames_jsonl.exists():
            return None
        text = self.frames_jsonl.read_text(errors="replace")
        if not text or text.endswith("\n"):
            return None
        last = text.rsplit("\n", 1)[-1]
        try:
            json.loads(last)
        except NOT_JSON:
            return last
        return None

    def frames(self) -> list[FrameRecord]:
        return [self._validated(FrameRecord, number, data) for number, data in self._lines()]

    def wand_frames(self) -> list[WandFrameRecord]:
        return [self._validated(WandFrameRecord, number, data) for number, data in self._lines()]

    def frame_count(self) -> int:
        return len(self._lines())

    def _validated(self, model: type[RecordT], number: int, data: dict[str, Any]) -> RecordT:
        try:
            return model.model_validate(data)
        except ValidationError:
            raise SessionError(f"{self.frames_jsonl} line {number} is not a {model.__name__}; the session cannot be trusted") from None

    def verify_image(self, relative: str, sha256: str | None, what: str) -> Path:
        """The path of a recorded image, after checking it exists and matches its sha256."""
        path = self.root / relative
        if sha256 is None or not path.exists() or sha256_of(path) != sha256:
            raise SessionError(f"{self.root}: {what} ({relative}) is missing or does not match its sha256")
        return path


# -- calibration results -------------------------------------------------------------------


def opencv_coefficients(distortion: dict[str, float] | None, lens_model: str = "opencv") -> np.ndarray:
    """k1 k2 p1 p2 k3 as OpenCV takes them (5), and k4 k5 k6 (8) when the record has the
    rational terms, and s1..s4 (12) when it has the thin prism's, from a record's distortion (a
    coefficient not estimated is 0); a fisheye's
    k1..k4 as OpenCV's fisheye module takes them."""
    d = distortion or {}
    if lens_model == "fisheye":
        return np.array([d.get(name, 0.0) for name in ("k1", "k2", "k3", "k4")])
    rational, prism = OPENCV_COEFFICIENT_NAMES[5:8], OPENCV_COEFFICIENT_NAMES[8:12]
    if any(n in d for n in prism):
        return np.array([d.get(name, 0.0) for name in OPENCV_COEFFICIENT_NAMES])
    names = OPENCV_COEFFICIENT_NAMES[:5] + (rational if any(n in d for n in rational) else ())
    return np.array([d.get(name, 0.0) for name in names])


class Estimate(Record):
    """A camera matrix and its five named intrinsics (paper 000, section 2.1), pixels."""

    K: Matrix3x3
    fu: float
    fv: float
    skew: float
    u0: float
    v0: float


class LinearEstimate(Estimate):
    """Paper 000's linear solve, as the refinement's seed and for comparison."""

    condition_number: float


class ZeroSkewModel(Estimate):
    """The refinement rerun with skew held at 0, for consumers that ignore K[0, 1]; what the
    constraint cost is ``rms_increase_px`` (its RMS less the free model's)."""

    std: dict[str, float]
    covariance: SquareMatrix
    distortion: dict[str, float] | None = Field(description="k1 k2 p1 p2, and k3 or k3-k6 when estimated (OpenCV's model)")
    lens_model: Literal["opencv", "fisheye"] = Field("opencv", description="the lens model ``distortion`` is of")
    rms_reprojection_px: float
    rms_increase_px: float

    @property
    def lens_coefficients(self) -> np.ndarray:
        return opencv_coefficients(self.distortion, self.lens_model)


class HalfCalibration(Estimate):
    """One half of a --split: its groups and the refinement of them alone."""

    groups: list[int]
    std: dict[str, float]


class SplitCheck(Record):
    """``rig calibrate --split``: the groups calibrated as two disjoint halves (mrcal's
    cross-validation); their projection difference beside their combined 1-sigma."""

    a: HalfCalibration
    b: HalfCalibration
    median_difference_px: float
    max_difference_px: float
    max_sigmas: float = Field(description="the largest difference over the image, in combined sigmas")
    consistent: bool
    verdict: str


class LensCheck(Record):
    """Whether the lens model is enough (``calib.selfcal.adequacy``): the refinement's radial
    residual per ring around the principal point, inner to outer, and its chi-squared; and
    the residual per sector of direction, beyond a third of the largest radius."""

    radius_px: list[float]
    radial_mean_px: list[float]
    radial_error_px: list[float]
    chi2: float
    dof: int
    p_value: float
    adequate: bool
    azimuth_deg: list[float] | None = Field(None, description="sector centres around the principal point (from +u towards +v)")
    azimuth_mean_px: list[tuple[float, float]] | None = Field(None, description="per sector, the mean (radial, tangential) residual")
    azimuth_error_px: list[tuple[float, float]] | None = None
    azimuth_chi2: float | None = None
    azimuth_dof: int | None = None
    azimuth_p_value: float | None = Field(None, description="the chance noise alone turns with the direction so much")
    lens_model: str | None = Field(
        None,
        description="the model refined: opencv4 (k1 k2 p1 p2), opencv5 (and k3), opencv8 (and the rational k4; k5 k6 held at"
        " zero), opencv12 (and the thin prism's s1..s4), fisheye (Kannala-Brandt k1 k2 k3 k4)",
    )
    chosen_because: str | None = Field(None, description="with [calibration] lens_model = 'auto': which model and why")


class VignettingRecord(Record):
    """The sensor's brightness field the tracks measured (``calib.selfcal.flat_field``)."""

    darkest_share: float = Field(description="the field's darkest point over its brightest (1: none)")
    divided_out: bool = Field(description="whether the frames were tracked with it divided out (darker than 80 %)")
    tracks_used: int


class ErrorBudgetRecord(Record):
    """What the estimate's 1-sigma is made of: per parameter the statistical part (the
    refinement's covariance), each systematic term propagated from the stage's stated
    uncertainty (``stage_geometry``: the axis map used and what is not known of it), and the
    total, sqrt(statistical^2 + systematic^2); ``total_covariance`` in ``parameter_names``' order."""

    stage_geometry: StageGeometryConfig
    statistical: dict[str, float]
    terms: dict[str, dict[str, float]]
    systematic: dict[str, float]
    total: dict[str, float]
    total_covariance: SquareMatrix


class SelfcalResult(VersionedRecord, Estimate):
    """``calibration.json``: a calibrated camera (paper 000's method) that loads and saves.

    ``covariance`` is the full covariance of ``parameter_names`` (fu, fv, skew, u0, v0, then
    k1 k2 p1 p2 when estimated) from the bundle adjustment; ``frame_rms_px`` the reprojection
    RMS of every frame used, by name. Null fields for ``method = linear`` are those only the
    refinement gives."""

    schema_version: Literal[2] = SELFCAL_RESULT_VERSION

    kind: Literal["selfcal"] = "selfcal"
    method: SelfcalMethod
    image_size: tuple[int, int] = Field(description="(width, height), pixels")
    std_statistical: dict[str, float] | None = Field(
        description="1-sigma from the measurements' noise alone (the bundle adjustment's covariance), refined only"
    )
    std_total: dict[str, float] | None = Field(
        description="1-sigma of the statistical part and the stage's stated uncertainty together (the error budget's"
        " total): the one to judge the calibration by; refined only"
    )
    parameter_names: list[str]
    covariance: SquareMatrix | None
    distortion: dict[str, float] | None = Field(
        description="k1 k2 p1 p2, and k3 or k3-k6 when estimated (OpenCV's model); a fisheye's k1 k2 k3 k4 (Kannala-Brandt)"
    )
    lens_model: Literal["opencv", "fisheye"] = Field(
        "opencv",
        description="the lens model ``distortion`` is of: OpenCV's polynomial, or its fisheye (lens_check says which coefficients)",
    )
    rms_reprojection_px: float | None
    frame_rms_px: dict[str, float]
    frames_used: int
    frames_rejected: int
    rejected: dict[str, str | None]
    messages: list[str]
    linear: LinearEstimate
    zero_skew: ZeroSkewModel | None = Field(None, description="the refit with skew 0 that exports use (refined only)")
    split: SplitCheck | None = Field(None, description="the split-halves check, when asked for (--split)")
    budget: ErrorBudgetRecord | None = Field(None, description="statistical and systematic 1-sigma (refined only)")
    lens_check: LensCheck | None = Field(None, description="whether the lens model is enough (refined only)")
    vignetting: VignettingRecord | None = Field(None, description="the vignetting the tracks measured (refined only)")
    stage_to_camera: Matrix3x3
    plan: Plan | None = None
    script: dict[str, Any] | None = None

    @property
    def camera_matrix(self) -> np.ndarray:
        return np.asarray(self.K, float)

    @property
    def distortion_coefficients(self) -> np.ndarray:
        return opencv_coefficients(self.distortion, self.lens_model)

    def parameters(self) -> dict[str, float]:
        return {name: float(getattr(self, name)) for name in PARAMETER_NAMES}

    @model_validator(mode="before")
    @classmethod
    def _from_version_1(cls, data: Any) -> Any:
        """A version-1 record's ``std`` is its statistical 1-sigma; its total is its budget's."""
        if not isinstance(data, dict) or data.get("schema_version") != 1:
            return data
        old = dict(data)
        statistical = old.pop("std", None)
        budget = old.get("budget")
        total = budget.get("total") if isinstance(budget, dict) else statistical
        return {**old, "schema_version": SELFCAL_RESULT_VERSION, "std_statistical": statistical, "std_total": total}

    def camera_model(self) -> CameraModel:
        """The calibrated camera as ``calib.compare`` takes it (with its covariance if refined)."""
        covariance = np.asarray(self.covariance, float) if self.covariance is not None else None
        names = tuple(self.parameter_names) if covariance is not None else ()
        estimated = max(4, len(self.distortion or {}))  # the coefficients the covariance has rows for
        return CameraModel(
            self.camera_matrix, self.distortion_coefficients[:estimated], self.image_size, covariance, names, lens_model=self.lens_model
        )


class WandCamera(Record):
    """One camera a wand calibrated, and where it is: a point X in camera 0's frame is
    ``R @ X + T_mm`` in this camera's (camera 0's own pose is the identity)."""

    image_size: tuple[int, int] = Field(description="(width, height), pixels")
    K: Matrix3x3
    distortion: list[float] = Field(description="k1 k2")
    R: Matrix3x3
    T_mm: list[float]

    def model(self) -> CameraModel:
        """The camera as the calibration core's camera model (without a covariance)."""
        return CameraModel(np.asarray(self.K, float), np.asarray(self.distortion, float), self.image_size)


class WandResult(VersionedRecord):
    """``wand_calibration.json``: the cameras a wand calibrated (paper 002's method), ``cameras[i]``
    camera i, its pose relative to camera 0."""

    schema_version: Literal[2] = WAND_RESULT_VERSION
    kind: Literal["wand"] = "wand"
    method: WandMethod
    bar_length_mm: float
    cameras: list[WandCamera] = Field(min_length=2)
    std: dict[str, float]
    parameter_names: list[str]
    covariance: SquareMatrix | None
    wand_score: float
    rms_reprojection_px: float | None
    frames: int
    frames_used: int
    markers_dropped: dict[str, int]
    convention: str = "a point X in camera 0's frame is cameras[i].R @ X + cameras[i].T_mm in camera i's frame"

    @model_validator(mode="before")
    @classmethod
    def _from_a_pair(cls, data: Any) -> Any:
        """A version-1 record (``K_left``, ``K_right``, one ``R`` and ``T_mm``) as its two cameras."""
        if not isinstance(data, dict) or data.get("schema_version") != 1:
            return data
        old = dict(data)
        size = old.pop("image_size", None)
        R, T = old.pop("R", None), old.pop("T_mm", None)
        first = {"image_size": size, "K": old.pop("K_left", None), "distortion": old.pop("distortion_left", None)}
        second = {"image_size": size, "K": old.pop("K_right", None), "distortion": old.pop("distortion_right", None)}
        old.pop("convention", None)
        return {
            **old,
            "schema_version": WAND_RESULT_VERSION,
            "cameras": [{**first, "R": np.eye(3).tolist(), "T_mm": [0.0, 0.0, 0.0]}, {**second, "R": R, "T_mm": T}],
        }


class MeasuredValue(Record):
    """A quantity ``rig validate`` measured, with its 1-sigma: ``std_statistical`` (the spread
    of the groups' own reconstructions over sqrt(groups)), ``std_calibration`` (the
    calibration's total covariance and the stage's stated geometry uncertainty, drawn), and
    their total."""

    value: float
    std_statistical: float
    std_calibration: float
    std_total: float


class RebuiltPlane(Record):
    """A plane of the rebuilt scene (planes numbered from 1, most points first)."""

    number: int
    normal: tuple[float, float, float] = Field(description="unit normal in the stage's axes, facing the camera")
    distance_mm: MeasuredValue = Field(description="from the camera centre with the stage at zero")
    points: int
    groups: int = Field(description="groups that saw it (each rebuilds it alone)")
    rms_mm: float = Field(description="the points' RMS distance from it")


class PlaneAngle(Record):
    planes: tuple[int, int]
    angle_deg: MeasuredValue = Field(description="between the normals, both facing the camera: 90 for perpendicular walls")


class ValidationCheck(Record):
    """A measured value against what it should be: a world file's truth (a simulated
    session) or a user's ``--known``."""

    name: str = Field(description="angle12, distance1, ...")
    measured: float
    expected: float
    source: Literal["world", "known"]
    std_total: float
    sigmas: float = Field(description="|measured - expected| / std_total")
    consistent: bool = Field(description="within VALIDATION_SIGMAS")


VALIDATION_SIGMAS = 3.0


class ValidationResult(VersionedRecord):
    """``validation.json``: ``rig validate``'s reconstruction of a session's scene."""

    kind: Literal["validation"] = "validation"
    calibration: str = Field(description="the calibration.json the scene was rebuilt with")
    point_pairs: int
    planes: list[RebuiltPlane]
    angles: list[PlaneAngle]
    checks: list[ValidationCheck]
    messages: list[str]

    @property
    def consistent(self) -> bool:
        return all(check.consistent for check in self.checks)


ALL_RECORDS: tuple[type[Record], ...] = (SessionRecord, FrameRecord, WandFrameRecord, SelfcalResult, WandResult, ValidationResult)


def write_schemas(directory: str | os.PathLike[str]) -> list[Path]:
    """The JSON schema of every record into ``directory`` (docs/schemas in the tree)."""
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    written = []
    for model in ALL_RECORDS:
        path = directory / f"{model.__name__}.schema.json"
        write_json_atomic(path, model.model_json_schema())
        written.append(path)
    return written


if __name__ == "__main__":  # python -m rig.records docs/schemas
    import sys

    for written_path in write_schemas(sys.argv[1] if len(sys.argv) > 1 else "docs/schemas"):
        print(written_path)
