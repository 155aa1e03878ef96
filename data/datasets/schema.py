"""Layout of a daft-rl trajectory file (one HDF5 file per dataset, episodes concatenated along time).

Row ``t`` of an episode holds frame ``o_t`` with its ground truth, and the step taken from it: the action
``a_t``, its reward, whether it ended the episode, the contacts during it and the object it moved. The last
row of every episode is its final frame and has no step (zero action, zero reward, action target -1).

==================  ======================  =============================================================
dataset             shape / dtype           meaning
==================  ======================  =============================================================
``images``          (N, H, W, 3) uint8      rendered frames (optional: a symbolic dataset may lack them)
``masks``           (N, H, W) uint8         0 background, ``k + 1`` object ``k`` (optional: a file may lack it)
``objects``         (N, K, A) float32       attributes (``attribute_names``), zero where not ``valid``
``valid``           (N, K) bool             object ``k`` exists in this frame
``classes``         (N, K) int64            class index (``class_names``), -1 where not ``valid``
``actions``         (N, *action) int64/f32  action taken from the frame
``rewards``         (N,) float32            reward of that step
``terminated``      (N,) bool               the step ended the episode (success or failure)
``truncated``       (N,) bool               the step hit the step limit
``contacts``        (N, K, K) bool          objects in contact during the step
``action_targets``  (N,) int64              object moved by the step, -1 if none
``episode_ends``    (E,) int64              exclusive end row of each episode
(extra)             (N, K, ...)             scene extras, e.g. ``goal_positions``; ``goal_images`` (N, H, W, 3)
==================  ======================  =============================================================

File attributes: ``schema_version``, ``env_id``, ``env_options`` (JSON), ``seed``, ``package_version``,
``attribute_names`` and ``class_names`` (JSON), ``generator`` (JSON: policy, steps, episodes).

Every tuple of dataset names that code reads by is defined here, one name each; a ``daft-perception encode``
file adds the slot datasets of ``features.py``.
"""

SCHEMA_VERSION = 1

EPISODE_ENDS = "episode_ends"
CONTACTS_KEY = "contacts"

#: Per-row datasets, in the order they are written.
ROW_KEYS = (
    "images",
    "masks",
    "objects",
    "valid",
    "classes",
    "actions",
    "rewards",
    "terminated",
    "truncated",
    "contacts",
    "action_targets",
)

#: Row datasets a valid file may lack: frames (a symbolic dataset) and ground-truth segmentation.
OPTIONAL_KEYS = ("images", "masks")

#: Datasets of a frame ``o_t`` (a window of T steps reads T + 1 rows of them).
FRAME_KEYS = ("images", "masks", "objects", "valid", "classes", "goal_images")
#: Datasets of a step ``a_t`` (a window of T steps reads T rows of them).
STEP_KEYS = ("actions", "rewards", "terminated", "truncated", "contacts", "action_targets")
#: RGB frames, (N, H, W, 3) uint8.
RGB_KEYS = ("images", "goal_images")
#: What a symbolic world model reads of a frame: the objects, their presence and class.
OBJECT_KEYS = ("objects", "valid", "classes")
#: What a world model reads of a step (``contacts`` only for the interaction metrics).
TRANSITION_KEYS = ("actions", "rewards", "action_targets")
