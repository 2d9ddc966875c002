"""The exceptions biggrasp raises for bad input; the CLI prints them as one line."""


class BigGraspError(Exception):
    """Base class: a problem with the user's input or environment, stated in the message."""


class ConfigError(BigGraspError):
    """A configuration file or value is invalid; the message names the field and the allowed range."""


class MeshError(BigGraspError):
    """A mesh file cannot be used; the message names the file and the reason."""


class PluginError(BigGraspError):
    """A plugin is missing, fails to load, or implements a hook that does not exist."""


class SceneError(BigGraspError):
    """A scene document does not parse or cannot be reproduced."""


class RecordError(BigGraspError):
    """An MCAP run record cannot be written or read."""


class DatasetError(BigGraspError):
    """A dataset directory is missing, of another format version, mismatched or corrupt; the message names
    the directory and, where it applies, the store, array, scene and shard."""


class NetworkError(BigGraspError):
    """A network, its input or a checkpoint cannot be used: wrong image size or dtype, a checkpoint of another
    gripper or format version, a head that does not fit the data; the message names which."""
