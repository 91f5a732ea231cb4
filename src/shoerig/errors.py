"""Exceptions raised by shoerig.

Every error a user can cause (a malformed campaign, an unreadable video, an
impossible parameter) is a subclass of :class:`ShoerigInputError`, which the
command line turns into one message on stderr and exit status 2. Anything else
is an internal failure (exit status 1).
"""

from __future__ import annotations


class ShoerigInputError(ValueError):
    """Bad input from the user: the message names the file, key or frame."""


class CampaignError(ShoerigInputError):
    """A campaign folder or ``campaign.toml`` that cannot be used."""


class ParameterError(ShoerigInputError):
    """A physical parameter outside its admissible range."""
