"""MJCF names of the Qolo model and the scene (one place for every string the code looks up)."""

from pathlib import Path

from pipeline.types import QOLO_FOOTPRINT

#: A name that is one safe file-name component (scenario names, which name their run folder;
#: replay dataset names, which name a data file; obstacle and pedestrian names, which name MuJoCo
#: elements): ASCII letters, digits, ``.``, ``_``, ``-``, 1-64 characters, starting with a letter
#: or a digit, so never ``..``, a path, or a hidden file.
SAFE_NAME = r"[A-Za-z0-9][A-Za-z0-9._-]{0,63}"
#: :data:`SAFE_NAME` in words (the configuration reference and the error messages).
SAFE_NAME_RULE = (
    "1-64 characters from A-Z a-z 0-9 . _ -, starting with a letter or a digit "
    "(a file-name component, never a path)"
)
#: An optional name: empty (a generated one is used) or a :data:`SAFE_NAME`.
NAME_OR_EMPTY = f"(?:{SAFE_NAME})?"

ASSETS_DIR = Path(__file__).resolve().parent.parent / "assets"
ROBOT_XML = ASSETS_DIR / "qolo.xml"
SCENE_XML = ASSETS_DIR / "scene.xml"

BASE_BODY = "base_link"
ROOT_JOINT = "root"
LEFT_WHEEL_JOINT = "left_wheel"
RIGHT_WHEEL_JOINT = "right_wheel"
LEFT_ACTUATOR = "left_wheel"
RIGHT_ACTUATOR = "right_wheel"
FOOTPRINT_GEOM = "footprint"
#: The low body (assets/qolo.xml): the footprint's outline below the capsule, static obstacles only.
LOW_BODY_GEOMS = ("low_body_front", "low_body_middle", "low_body_rear")
FRONT_LIDAR_SITE = "front_lidar"
REAR_LIDAR_SITE = "rear_lidar"
LIDAR_SITES = (FRONT_LIDAR_SITE, REAR_LIDAR_SITE)
FLOOR_GEOM = "floor"
TOP_CAMERA = "top"
FOLLOW_CAMERA = "follow"

# Geometry (metres), the same numbers as in assets/qolo.xml.
WHEEL_RADIUS_M = 0.152
TRACK_M = 0.548
FOOTPRINT_FRONT_X_M = QOLO_FOOTPRINT.front_x_m  # one definition: pipeline.types.QOLO_FOOTPRINT
FOOTPRINT_REAR_X_M = QOLO_FOOTPRINT.rear_x_m
FOOTPRINT_RADIUS_M = QOLO_FOOTPRINT.radius_m
FOOTPRINT_Z_M = 0.55
# The low body: the footprint's outline from LOW_BODY_BOTTOM_Z_M up to the capsule axis
# FOOTPRINT_Z_M; obstacles lower than the axis touch it (LOW_OBSTACLE_CONTYPE).
LOW_BODY_BOTTOM_Z_M = 0.01
#: Obstacles lower than this are refused (sim/config.py): Qolo rolls over such a floor feature
#: (a castor of radius 0.04 m meets a step of half its radius at 60° from the vertical, a driven
#: wheel of radius 0.152 m at 30°), which the simulation has no model for.  The low body's bottom
#: is 1 cm below it, so an obstacle of this height still overlaps it when the robot pitches.
MIN_OBSTACLE_HEIGHT_M = 0.02

# Collision bits (see the header of assets/qolo.xml).
PEDESTRIAN_CONTYPE = 4
PEDESTRIAN_CONAFFINITY = 2
PEDESTRIAN_SOLREF_TIMECONST_S = 0.2  # soft contact with kinematic pedestrians (see sim/world.py)
OBSTACLE_CONTYPE = 8
OBSTACLE_CONAFFINITY = 2
# Added to the contype of an obstacle lower than FOOTPRINT_Z_M: the low body's conaffinity, so
# that taller obstacles meet the footprint capsule alone.
LOW_OBSTACLE_CONTYPE = 16

# Geom group seen by the LIDAR rays (robot geoms are in groups 1 and 3, the floor in group 2).
LIDAR_VISIBLE_GROUP = 0
