"""Which topics a recorder takes: explicit names, an include and an exclude regular expression."""
from __future__ import annotations

from dataclasses import dataclass
import re

from lct_ff.errors import LctFfError


@dataclass(frozen=True)
class TopicFilter:
    """Select topics by name.

    Parameters
    ----------
    topics : tuple of str
        Exact names always taken (unless excluded); empty strings are ignored.
    include : str
        Regular expression (``re.fullmatch``) for further topics; ``''`` takes none when
        ``topics`` is given, every topic otherwise.
    exclude : str
        Regular expression (``re.fullmatch``) of topics never taken; ``''`` excludes none.
    include_hidden : bool
        Take hidden topics (a path component starting with ``_``).
    """

    topics: tuple[str, ...] = ()
    include: str = ''
    exclude: str = ''
    include_hidden: bool = False

    def __post_init__(self):
        names = tuple(t for t in self.topics if t)
        for t in names:
            if not t.startswith('/'):
                raise LctFfError(f'topic {t!r} must be an absolute name starting with "/"')
        object.__setattr__(self, 'topics', names)
        for field in ('include', 'exclude'):
            try:
                re.compile(getattr(self, field))
            except re.error as exc:
                raise LctFfError(f'{field} regular expression {getattr(self, field)!r} is '
                                 f'invalid: {exc}') from None

    def accepts(self, name: str) -> bool:
        if self.exclude and re.fullmatch(self.exclude, name):
            return False
        if name in self.topics:
            return True
        if not self.include_hidden and any(p.startswith('_') for p in name.split('/')):
            return False
        if self.include:
            return re.fullmatch(self.include, name) is not None
        return not self.topics
