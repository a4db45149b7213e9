"""The dataset contract (docs/DATASET.md) as data: the one place that names the columns,
their types, the MCAP topics and the schema version.

The generator's writers (`generate/writers/`) and the evaluator's readers
(`bodyx_eval/readers/`) both import these names instead of restating them, so a column
renamed here is renamed for both, and `tests/test_contract.py` checks docs/DATASET.md
against this module. Standard library only: importing the contract must not pull in a
writer's or a reader's dependencies.
"""
from __future__ import annotations

import re
from dataclasses import dataclass

# The newest version this contract knows (readers take every minor of its major). A writer
# stamps a dataset with `dataset_schema_version(image_codec)`: the oldest version that holds it.
SCHEMA_VERSION = "1.2"
SCHEMA_MAJOR = int(SCHEMA_VERSION.partition(".")[0])

# What each minor version of the current major holds or adds (docs/DATASET.md, Version
# history, states the same lines). A minor version only adds: a dataset of an older minor
# stays valid and its shards are checked as that version wrote them (`mcap_layout`).
SCHEMA_HISTORY = {
    "1.0": "Parquet and MCAP shards; an MCAP message is stamped with its frame's `t_ns`.",
    "1.1": "MCAP shards add the colour-coded masks `/camera/left/mask_colour` and `/camera/right/mask_colour`, "
           "and stamp every message `t_ns` after 2000-01-01T00:00:00Z (`MCAP_EPOCH_NS`).",
    "1.2": "Parquet image cells may be `raw-zstd` (manifest `image_codec`): the image's NPY file "
           "in one zstd frame; a dataset without `image_codec` is PNG.",
}

# The schema version is also stored inside each Parquet shard, under this metadata key.
PARQUET_SCHEMA_METADATA_KEY = "bodyx.schema_version"

# The top-level keys of manifest.json: a reader needs the first four, a finished dataset has all.
READER_KEYS = ("schema_version", "robot", "cameras", "shards")
MANIFEST_KEYS = ("schema_version", "generator", "config", "seed", "pybullet", "robot", "cameras", "shards", "totals")
CAMERA_KEYS = ("width", "height", "K", "baseline", "near", "far", "fov_y_deg", "depth_unit", "convention",
               "left_to_right")

# Where each shard format lives in the dataset directory: (sub-directory, file suffix).
SHARD_LAYOUT = {"parquet": ("frames", ".parquet"), "mcap": ("mcap", ".mcap")}


def shard_path(fmt: str, episode: int) -> str:
    """The relative path of an episode's shard in format `fmt`; a format outside the
    contract (a plugin writer's) gets `<fmt>/episode-NNNNNN.<fmt>`."""
    subdir, suffix = SHARD_LAYOUT.get(fmt, (fmt, f".{fmt}"))
    return f"{subdir}/episode-{episode:06d}{suffix}"


@dataclass(frozen=True)
class Column:
    """One Parquet column. `dtype` is the stored scalar type (Arrow's name); lists have
    `length` items (`"N"`: one per manifest joint). Images are PNG bytes that decode to
    `channels` x `image_dtype`."""

    name: str
    dtype: str
    length: int | str | None = None
    channels: int | None = None
    image_dtype: str | None = None

    @property
    def kind(self) -> str:
        """`int`, `list` or `image`: how a reader turns a stored value into a frame value."""
        if self.channels is not None:
            return "image"
        return "list" if self.length is not None else "int"

    @property
    def doc_type(self) -> str:
        """The type as docs/DATASET.md writes it."""
        if self.length is not None:
            return f"fixed_size_list<{self.dtype}>[{self.length}]"
        return self.dtype


JOINTS_LENGTH = "N"
COLUMNS: tuple[Column, ...] = (
    Column("episode", "int32"),
    Column("frame", "int32"),
    Column("t_ns", "int64"),
    Column("joints", "float32", JOINTS_LENGTH),
    Column("base_pose", "float32", 3),
    Column("left_rgb", "binary", channels=3, image_dtype="uint8"),
    Column("right_rgb", "binary", channels=3, image_dtype="uint8"),
    Column("left_depth", "binary", channels=1, image_dtype="uint16"),
    Column("left_mask", "binary", channels=1, image_dtype="uint16"),
    Column("right_mask", "binary", channels=1, image_dtype="uint16"),
    Column("T_world_left", "float64", 16),
)
COLUMN_NAMES = tuple(c.name for c in COLUMNS)
INT_COLUMNS = tuple(c.name for c in COLUMNS if c.kind == "int")
LIST_COLUMNS = tuple(c.name for c in COLUMNS if c.kind == "list")
IMAGE_COLUMNS = tuple(c.name for c in COLUMNS if c.kind == "image")


def column(name: str) -> Column:
    return COLUMNS[COLUMN_NAMES.index(name)]


# Every image cell of a Parquet shard (and every colour image of an MCAP shard) is a PNG:
# a reader checks these eight bytes before it decodes, so a JPEG (or anything else OpenCV
# would happily decode) is refused instead of scored.
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
# ----------------------------------------------------------------------- image codecs
# How Parquet image cells are encoded (`bodyx-generate --image-codec`). `png` is every
# dataset's before 1.2 and the default. `raw-zstd` is the image as an NPY file (numpy's
# own format: its header names dtype and shape) compressed into one zstd frame with a
# content size and a checksum, so any zstd library plus numpy decodes a cell alone:
# `numpy.load(io.BytesIO(zstandard.ZstdDecompressor().decompress(cell)))`. It encodes
# in a tenth and decodes in a fifth of a PNG's time, at about 1.4x the bytes for noisy RGB
# and fewer for depth and masks (benchmarks/generate_overhead.py, eval_throughput.py).
# MCAP shards keep their layout whatever the codec (Foxglove reads neither as an image):
# a non-PNG codec with the `mcap` format is refused.
PNG_CODEC = "png"
IMAGE_CODECS = (PNG_CODEC, "raw-zstd")
DEFAULT_IMAGE_CODEC = PNG_CODEC
IMAGE_CODECS_SINCE = "1.2"   # the schema version whose manifests may name a codec other than PNG
MANIFEST_IMAGE_CODEC = "image_codec"   # the manifest key; absent = PNG
ZSTD_MAGIC = b"\x28\xb5\x2f\xfd"   # every zstd frame starts with it (RFC 8878)


def dataset_schema_version(image_codec: str) -> str:
    """The version a dataset with `image_codec` is written under: the oldest that holds it.
    A PNG dataset uses nothing 1.2 adds, so it stays 1.1 and its shards keep their bytes
    (older readers read it too); any other codec needs IMAGE_CODECS_SINCE."""
    return "1.1" if image_codec == PNG_CODEC else IMAGE_CODECS_SINCE


def manifest_image_codec(manifest: dict[str, object]) -> object:
    """The codec of a manifest's Parquet image cells: its `image_codec`, PNG when absent
    (every dataset before 1.2). Not checked here: the manifest schema refuses an unknown one."""
    return manifest.get(MANIFEST_IMAGE_CODEC, PNG_CODEC)


# Mask values: 0 is the world, every other value must be a key of the manifest's robot.parts.
WORLD_LABEL = 0
MASK_COLUMNS = tuple(name for name in IMAGE_COLUMNS if name.endswith("_mask"))


def mask_labels(parts: dict[str, object]) -> tuple[int, ...]:
    """The mask values a dataset may hold: the world's and its robot.parts keys, sorted."""
    return tuple(sorted({WORLD_LABEL, *(int(k) for k in parts)}))


# One RGB colour per mask value, for the images a person looks at: the rerun viewer's
# AnnotationContext (`bodyx_eval/view/frames.py`) and the MCAP shards' colour-coded masks.
# Opaque and far apart, so a part is seen at a glance even as a sliver at the image's edge;
# the world near-black rather than transparent, which showed the (white) view background.
MASK_WORLD_COLOUR = (30, 30, 30)
# Yellow, orange, magenta and cyan are left out: a judgement's colours (bodyx_eval/colours.py)
# are those, and a part must not be taken for one.
MASK_PART_COLOURS = ((230, 25, 75), (60, 180, 75), (0, 130, 200), (145, 30, 180),
                     (0, 128, 128), (170, 110, 40), (128, 128, 0), (0, 0, 128))


def mask_colour(label: int) -> tuple[int, int, int]:
    """The RGB colour of mask value `label`: the world's for 0; part k's is the k-th of
    MASK_PART_COLOURS (cycling past the eighth part)."""
    if label == WORLD_LABEL:
        return MASK_WORLD_COLOUR
    return MASK_PART_COLOURS[(label - 1) % len(MASK_PART_COLOURS)]


# ----------------------------------------------------------------------------- MCAP
LEFT_FRAME, RIGHT_FRAME, WORLD_FRAME = "left_camera", "right_camera", "world"


@dataclass(frozen=True)
class ImageTopic:
    """The MCAP topic of an image column. `encoding` "png" means a CompressedImage with
    the Parquet PNG bytes; anything else is the RawImage encoding of the decoded pixels."""

    topic: str
    frame_id: str
    encoding: str

    @property
    def schema(self) -> str:
        return "foxglove.CompressedImage" if self.encoding == "png" else "foxglove.RawImage"


IMAGE_TOPICS = {
    "left_rgb": ImageTopic("/camera/left/image", LEFT_FRAME, "png"),
    "right_rgb": ImageTopic("/camera/right/image", RIGHT_FRAME, "png"),
    "left_depth": ImageTopic("/camera/left/depth", LEFT_FRAME, "16UC1"),
    "left_mask": ImageTopic("/camera/left/mask", LEFT_FRAME, "mono16"),
    "right_mask": ImageTopic("/camera/right/mask", RIGHT_FRAME, "mono16"),
}
# A colour-coded copy of each mask for people (a 16-bit mask of labels 0..3 shows black):
# an 8-bit RGB PNG, each pixel `mask_colour` of the exact mask's value. Readers take the
# labels from the exact mask only; `verify` checks the copy against it.
MASK_COLOUR_TOPICS = {
    "left_mask": ImageTopic("/camera/left/mask_colour", LEFT_FRAME, "png"),
    "right_mask": ImageTopic("/camera/right/mask_colour", RIGHT_FRAME, "png"),
}
CALIBRATION_TOPICS = {LEFT_FRAME: "/camera/left/calibration", RIGHT_FRAME: "/camera/right/calibration"}
TF_TOPIC = "/tf"
JOINTS_TOPIC = "/joint_states"
FRAME_TOPIC = "/bodyx/frame"
FRAME_RECORD = "bodyx.Frame"
MANIFEST_METADATA = "bodyx.manifest"
URDF_ATTACHMENT = "robot.urdf"

# The time base of every MCAP message (log time, publish time and header stamp): a frame's
# `t_ns` (time since the episode start, as in Parquet) after a fixed epoch, 2000-01-01T00:00:00Z.
# rerun's MCAP importer makes every such stamp a timestamp since the Unix epoch (`t_ns` alone
# would read 1970-01-01); from this epoch the time of day is the time into the episode.
# Fixed, not the time of generation, so that shards stay byte-identical for a seed.
MCAP_EPOCH_NS = 946_684_800_000_000_000


def mcap_time(t_ns: int) -> int:
    """The MCAP stamp (ns since the Unix epoch) of a frame at `t_ns` into its episode."""
    return MCAP_EPOCH_NS + int(t_ns)


# Every topic of a shard and its schema: one message of each per frame.
MCAP_SCHEMAS = {
    **{t.topic: t.schema for t in IMAGE_TOPICS.values()},
    **{t.topic: t.schema for t in MASK_COLOUR_TOPICS.values()},
    **{topic: "foxglove.CameraCalibration" for topic in CALIBRATION_TOPICS.values()},
    TF_TOPIC: "foxglove.FrameTransforms",
    JOINTS_TOPIC: "foxglove.JointStates",
    FRAME_TOPIC: FRAME_RECORD,
}
# The schema version whose MCAP shards first carry MASK_COLOUR_TOPICS and the MCAP_EPOCH_NS time base.
MCAP_COLOUR_MASKS_SINCE = "1.1"


@dataclass(frozen=True)
class McapLayout:
    """What an MCAP shard of one schema version holds: every topic and its schema, the
    colour-coded mask topics among them (none before MCAP_COLOUR_MASKS_SINCE), and the
    epoch its stamps count `t_ns` from (0 before it: the stamp is `t_ns` itself)."""

    schemas: dict[str, str]
    mask_colour_topics: dict[str, ImageTopic]
    epoch_ns: int

    def time(self, t_ns: int) -> int:
        """The stamp (log time, publish time, header stamp) of a frame at `t_ns`."""
        return self.epoch_ns + int(t_ns)


def _minor_order(version: str) -> tuple[int, int]:
    major, _, minor = version.partition(".")
    return int(major), int(minor)


def mcap_layout(version: object) -> McapLayout:
    """The MCAP layout of a shard of schema `version` (a manifest's "MAJOR.MINOR"): the
    one place that knows which minor version added what to MCAP shards. A minor version
    newer than this contract's gets the newest layout it knows (readers accept a newer
    minor); a value that is no version gets this contract's (the manifest check reports it)."""
    if not (isinstance(version, str) and re.fullmatch(r"[0-9]+\.[0-9]+", version)):
        version = SCHEMA_VERSION
    if _minor_order(version) >= _minor_order(MCAP_COLOUR_MASKS_SINCE):
        return McapLayout(MCAP_SCHEMAS, MASK_COLOUR_TOPICS, MCAP_EPOCH_NS)
    colour = {t.topic for t in MASK_COLOUR_TOPICS.values()}
    return McapLayout({t: s for t, s in MCAP_SCHEMAS.items() if t not in colour}, {}, 0)

# The JSON record of `/bodyx/frame`: the exact values behind the Parquet scalar columns.
RECORD_COLUMNS = ("episode", "frame", "t_ns", "base_pose", "T_world_left")
FRAME_RECORD_SCHEMA = {
    "title": FRAME_RECORD,
    "type": "object",
    "properties": {
        name: (
            {"type": "integer"}
            if column(name).kind == "int"
            else {"type": "array", "items": {"type": "number"},
                  "minItems": column(name).length, "maxItems": column(name).length}
        )
        for name in RECORD_COLUMNS
    },
    "required": list(RECORD_COLUMNS),
}
