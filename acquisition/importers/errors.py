"""Errors of the bag importer; every message names the bag and, where it applies, the topic."""

from __future__ import annotations

from acquisition.errors import AcquisitionError


class BagImportError(AcquisitionError, ValueError):
    """A bag cannot be imported as asked (not a bag, a missing role, a wrong message type)."""


class NotABagError(BagImportError):
    """The path is neither a ROS 1 ``.bag`` nor a ROS 2 bag folder."""


class MissingRoleError(BagImportError):
    """A role the session needs has no topic in the bag."""


class WrongTypeError(BagImportError):
    """A topic's message type does not fit the role it was given."""


class ProfileError(BagImportError):
    """An unknown profile, a bad ``--map``, or an arm that cannot be chosen."""
