"""One decoder for a target source's byte stream: AIS and radar sentences interleaved.

An NMEA multiplexer on board often merges the AIS receiver (``!AIVDM``) and the radar's
ARPA output (``$RATTM``, ``$RATLL``) onto one port; `TargetDecoder` handles both.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from drivers.errors import UnsupportedMessageError
from drivers.framing import StreamDecoder
from drivers.messages import TargetObservation
from drivers.radar import HeadingSource, RadarSentenceDecoder

if TYPE_CHECKING:
    from drivers.ais import AisSentenceDecoder


class TargetDecoder(StreamDecoder[TargetObservation]):
    """Stateful decoder of a mixed AIS + radar NMEA stream into target observations."""

    def __init__(
        self,
        source: str | None = None,
        *,
        own_heading_rad: HeadingSource | None = None,
        fragment_timeout_s: float = 2.0,
    ) -> None:
        """Decode AIS and TTM/TLL; ``source`` ``"ais"`` or ``"radar"`` keeps only that kind."""
        if source not in (None, "ais", "radar"):
            raise ValueError(f"source {source!r} is not 'ais', 'radar' or None (both)")
        self.source = source
        self._fragment_timeout_s = fragment_timeout_s
        self._ais: AisSentenceDecoder | None = None
        self.radar = RadarSentenceDecoder(own_heading_rad)
        super().__init__(self._dispatch)

    @property
    def ais(self) -> AisSentenceDecoder:
        """The AIS decoder, made (and pyais imported) on the first AIS sentence."""
        if self._ais is None:
            from drivers.ais import AisSentenceDecoder

            self._ais = AisSentenceDecoder(fragment_timeout_s=self._fragment_timeout_s)
        return self._ais

    def _dispatch(self, line: str, t: float) -> list[TargetObservation]:
        """Send ``!`` sentences to the AIS decoder and ``$`` sentences to the radar one."""
        kind = "ais" if line.startswith("!") else "radar"
        if self.source is not None and kind != self.source:
            raise UnsupportedMessageError(f"{kind} sentence on a {self.source}-only stream")
        if kind == "ais":
            return self.ais.decode(line, t)
        return self.radar.decode(line, t)
