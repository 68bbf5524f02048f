"""The camera's move alphabet, defined once for the rules, the policy, the driver and the protocol.

The IBIS letters come from the original firmware's single-byte protocol; ravencam's framed protocol
carries the same letters inside checked frames (docs/design.md, "Commands").
"""

from __future__ import annotations

__all__ = ["MOVES", "LETTER_OF", "WORD_OF", "AXIS_OF", "NAME_OF", "OPPOSITE"]

MOVES = "IOUDLR"
# proposal word → letter: zoom in/out, tilt up/down, pan left/right
LETTER_OF = {"in": "I", "out": "O", "up": "U", "down": "D", "left": "L", "right": "R"}
WORD_OF = {letter: word for word, letter in LETTER_OF.items()}
AXIS_OF = {"I": "zoom", "O": "zoom", "U": "tilt", "D": "tilt", "L": "pan", "R": "pan"}
NAME_OF = {letter: f"{AXIS_OF[letter]} {WORD_OF[letter]}" for letter in MOVES}  # "I" → "zoom in"
OPPOSITE = {"I": "O", "O": "I", "U": "D", "D": "U", "L": "R", "R": "L"}
