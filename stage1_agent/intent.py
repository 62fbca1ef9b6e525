"""What an instruction asks of the ego-motion, parsed with plain rules.

The offline prompt VLM, the offline judge and the rule orchestrator all need the same reading of the
instruction; one deterministic parser keeps them consistent (a judge that read the instruction
differently from the prompter would make refinements chase noise).
"""

from __future__ import annotations

import re
from dataclasses import dataclass

MAX_TURN_DEG = 720.0  # stated sizes beyond these are read as these (a typo must not plan an endless route)
MAX_DISTANCE_M = 50.0
_NUMBER_WORDS = {"one": 1, "two": 2, "three": 3, "four": 4, "five": 5, "six": 6, "seven": 7, "eight": 8,
                 "nine": 9, "ten": 10, "half": 0.5, "a": 1}


# Which side of an obstacle a route passes on. The robot's own side: "around the pallet on the left", "steer
# left around", "pass to the left of", "go left of", "take the left side of" ...
_SIDE_OF_ROUTE = (
    r"\b(?:around|past|round|by|bypass\w*|avoid\w*)\s+(?:the\s+)?(?:stack of\s+)?[a-z]+\s+(?:on|to|by|along)\s+(?:the|its)\s+(left|right)\b",
    r"\b(?:steer|go|walk|head|move|swing|veer|keep|pass|stay|bear|detour|cut)\w*\s+(left|right)\s+(?:around|past|of|round)\b",
    r"\b(?:to|on)\s+the\s+(left|right)\s+(?:side\s+)?of\s+the\b",
    r"\b(?:take|use)\s+the\s+(left|right)\s+(?:side|way|gap)\b",
)
# ... or the obstacle's side as the robot sees it: "keep the cart on your right", "pass it on your left".
_SIDE_OF_OBSTACLE = r"\b(?:keep\w*|keeping|with|pass\w*|leav\w*|having)\s+(?:the\s+|it\s+|them\s+)?(?:stack of\s+)?(?:[a-z]+\s+)?on\s+your\s+(left|right)\b"


# Other ways of saying a turn or a walk, rewritten before any rule reads the words, so that the prompter, the
# grounding and the judge all read "take a left", "hang a right", "then another left", "turn to your left", "a
# left turn" as "turn left" / "turn right", and "make your way to" as "go to".
_PHRASES = (
    (re.compile(r"\b(?:tak|mak|hang|do|doing|swing)\w*\s+a\s+(left|right)(?:\s+turn)?\b"), r"turn \1"),
    (re.compile(r"\ba\s+(left|right)\s+turn\b"), r"turn \1"),
    (re.compile(r"\banother\s+(left|right)\b"), r"turn \1"),
    (re.compile(r"\b(turn|rotat|spin|pivot|bank|look)(\w*)\s+to\s+(?:the|your)\s+(left|right)\b"), r"\1\2 \3"),
    (re.compile(r"\bmak\w*\s+(?:your|its|the|one's)\s+way\b"), "go"),
    (re.compile(r"\b(turn|spin|swing)(\w*)\s+round\b"), r"\1\2 around"),
    # "swing left", "swing left around the corner": a turn; "swing left around the cart": a passing side
    (re.compile(r"\bswing\w*\s+(left|right)\b(?=\s+(?:a?round)\s+the\s+corner\b|(?!\s+(?:around|past|of|round)\b))"),
     r"turn \1"),
)


def normalise_words(text: str) -> str:
    """Lower-case `text` with every way of naming a turn (or a walk) the rules know written the one way they read."""
    text = text.lower().replace("\u2019", "'")
    for pattern, repl in _PHRASES:
        text = pattern.sub(repl, text)
    return text


# "... and stop about 2 m beyond it", "halt one and a half metres past the pallet", "six feet behind it"
_AMOUNT = {**_NUMBER_WORDS, "half a": 0.5, "a couple of": 2, "a couple": 2}
_UNIT_M = {"m": 1.0, "metre": 1.0, "metres": 1.0, "meter": 1.0, "meters": 1.0, "foot": 0.3048, "feet": 0.3048,
           "ft": 0.3048}
_NUMBER = r"\d+(?:[.,]\d+)?|" + "|".join(sorted((re.escape(k) for k in _AMOUNT), key=len, reverse=True))
_PAST_DISTANCE = re.compile(
    rf"\b(?P<n>{_NUMBER})(?P<half1>\s+and\s+a\s+half)?\s*(?P<unit>{'|'.join(sorted(_UNIT_M, key=len, reverse=True))})"
    r"(?P<half2>\s+and\s+a\s+half)?\s+(?:(?:further\s+|farther\s+|more\s+)?(?:past|beyond|behind|after)\b"
    r"|on\s+(?:its|their|the)\s+(?:far|other)\s+side)")


def stated_past_m(instruction: str) -> float | None:
    """How far (m) past an obstacle the words say the route ends ("stop about 2 m beyond it"), or None."""
    m = _PAST_DISTANCE.search(normalise_words(instruction))
    if m is None:
        return None
    n = m.group("n")
    value = float(n.replace(",", ".")) if n[0].isdigit() else float(_AMOUNT[n])
    if m.group("half1") or m.group("half2"):
        value += 0.5
    return value * _UNIT_M[m.group("unit")]


def pass_side(instruction: str) -> int:
    """+1 / -1 when the words say the route passes its obstacle on the left / right (the robot's side of it),
    0 when they name no side or both."""
    text = instruction.lower()
    sides = {1 if m == "left" else -1 for pattern in _SIDE_OF_ROUTE for m in re.findall(pattern, text)}
    sides |= {-1 if m == "left" else 1 for m in re.findall(_SIDE_OF_OBSTACLE, text)}
    return sides.pop() if len(sides) == 1 else 0


@dataclass(frozen=True)
class Intent:
    forward: int = 1  # +1 forward, -1 backward, 0 no translation along the view axis
    lateral: int = 0  # +1 left, -1 right, 0 none
    turn_sign: int = 0  # +1 left, -1 right, 0 no turn
    turn_deg: float = 0.0  # unsigned magnitude
    stop: bool = True  # the instruction ends at rest (goal, "stop", "halt")
    avoid: bool = False  # obstacle to pass around
    pass_side: int = 0  # +1 / -1: the words say the route passes its obstacle on the left / right (`pass_side`)
    follow_path: bool = False  # corridor / path / aisle following
    climb: int = 0  # +1 up, -1 down (drone)
    distance_m: float | None = None
    target: str = ""  # landmark named in the instruction, if any
    turn_phase: str = "middle"  # start | middle | end | throughout
    turn_any: bool = False  # a turn of the stated size is needed but either direction will do
    turn_explicit: bool = False  # magnitude stated (degrees, "around"); else only sign + "some turn" are checked
    stay: bool = False  # the instruction asks the robot not to move ("stay", "do not move", "wait here")
    understood: bool = True  # False: no motion vocabulary the parser reads (another language, noise)

    @property
    def moves(self) -> bool:
        """Whether the route translates; a turn in place that names a corridor or path ("rotate right
        until you face the end of the corridor") stays in place."""
        if self.turn_sign and self.forward == 0 and not self.lateral:
            return False
        return bool(self.forward or self.lateral or self.avoid or self.follow_path)

    @property
    def kind(self) -> str:
        """Coarse task kind, used as the long-term-memory key next to the embodiment."""
        if not self.understood:
            return "unknown"
        if self.stay:
            return "stay"
        if self.turn_sign and self.forward == 0:
            return "turning"
        if self.avoid:
            return "obstacle"
        if self.turn_sign or self.follow_path:
            return "path"
        return "straight"


# Words the parser reads as motion; an instruction with none of them is "not understood", never a default route.
_MOTION = (r"forward|forwards|ahead|straight|walk\w*|go|goes|going|head\w*|move\w*|drive|fly|proceed|continue|toward|towards|"
           r"follow|take|enter|cross|turn\w*|rotat\w*|yaw|bank|veer|curve|bear|pivot|spin|left|right|back|backward|backwards|"
           r"reverse|strafe|sideways|sidestep|step|shift|slide|ascend|climb|descend|rise|land|approach|reach|navigate|"
           r"avoid|pass|around|through|along|down|up|face|advance|travel|run|steer|circle|return|exit|leave|come|stay|"
           r"remain|wait|halt|stand|hold|stop|freeze|look")
_NEGATED_TARGET = (r"move\w*|go|walk\w*|head\w*|drive|fly|proceed|continue|turn\w*|rotat\w*|yaw|spin|pivot|veer|step|"
                   r"strafe|back|reverse|climb|ascend|descend|advance|travel|run|leave|enter|cross|pass|left|right|forward|"
                   r"forwards|ahead|backward|backwards|anywhere")
# "do not turn left", "never go past the door", "not left": the negated clause runs to the next clause boundary.
_NEGATION = re.compile(r"\b(?:don't|dont|do not|never|not|no)\s+(?:\w+\s+){0,2}?(?:" + _NEGATED_TARGET + r")\b.*?"
                       r"(?=[.,;!]|\b(?:but|and|instead|then|rather)\b|$)")
_STAY = re.compile(r"\b(stay\w*|remain\w*|wait\w*|stand still|standing still|hold (?:your |the )?position|hold still|"
                   r"freeze|halt|stop|keep still|be still|where you are|right here|in place)\b")
_KEEP_MOVING = r"\b(keep going|keep moving|without stopping|continue on|don't stop|do not stop)\b"


def _number(token: str) -> float | None:
    token = token.lower()
    if token in _NUMBER_WORDS:
        return float(_NUMBER_WORDS[token])
    try:
        return float(token)
    except ValueError:
        return None


def parse_instruction(text: str) -> Intent:
    """Read direction, turn, stopping, avoidance and distance from an English instruction.

    Negated clauses ("do not turn left") are dropped before the rules run; an instruction left with no motion
    but a negated one or a "stay" word asks the robot to stay; one with no motion vocabulary at all comes back
    with `understood=False` (and no motion), so that no caller mistakes it for "walk forward".
    """
    s = " " + normalise_words(text).replace("-", " ") + " "
    if not re.search(r"\b(?:" + _MOTION + r")\b", s):
        return Intent(forward=0, stop=True, understood=False)
    keeps_moving = bool(re.search(_KEEP_MOVING, s))
    negated = bool(_NEGATION.search(s))
    s = _NEGATION.sub(" ", s) if negated else s
    if not keeps_moving and (negated or _STAY.search(s)) and not re.search(r"\b(?:" + _MOTION + r")\b", _STAY.sub(" ", s)):
        return Intent(forward=0, stop=True, stay=True)
    turn_sign = 0
    turn_deg = 0.0
    m = re.search(r"\b(turn|rotate|yaw|bank|veer|curve|bear|pivot|spin)\w*\b[^.,;]*?\b(left|right|around)\b", s)
    if m is None:  # "look left at the red marker": a turn to look, not a walk
        m = re.search(r"\b(look)\w*\s+(left|right)\b", s)
    if m is None:
        m = re.search(r"\b(left|right)\s+(turn|rotation)\b", s)
        if m is not None:
            m = re.search(r"\b(left|right)\b", s)
    if m is not None:
        word = m.group(m.lastindex or 0) if m.lastindex else m.group(0)
        if "around" in m.group(0):
            turn_sign, turn_deg = 1, 180.0
        else:
            turn_sign = 1 if "left" in word else -1
            turn_deg = 90.0
            if re.search(r"\b(slight|slightly|a bit|a little|gentle|gently)\b", s):
                turn_deg = 30.0
        deg = re.search(r"(\d+(?:\.\d+)?)\s*(?:degrees|degree|deg|°)", s)
        if deg:
            turn_deg = min(float(deg.group(1)), MAX_TURN_DEG)
        if re.search(r"\b(half a turn|180)\b", s):
            turn_deg = 180.0
    elif re.search(r"\b(go|head|walk|move|drive|fly|continue|take)\b[^.,;]*\b(left|right)\b", s) and not re.search(
        r"\b(sideways|strafe|step (left|right)|shift)\b", s
    ):
        side = re.search(r"\b(left|right)\b", s)
        assert side is not None
        turn_sign = 1 if side.group(1) == "left" else -1
        turn_deg = 30.0 if re.search(r"\b(slight|slightly|a bit|a little|gentle|gently)\b", s) else 90.0
    lateral = 0
    lat = re.search(r"\b(strafe|sideways|sidestep|step|shift|slide)\b[^.,;]*?\b(left|right)\b", s)
    if lat is not None and not re.search(r"\bturn", lat.group(0)):
        lateral = 1 if lat.group(2) == "left" else -1
        if turn_sign and re.search(r"\b(strafe|sideways|sidestep|shift|slide)\b", s) and "turn" not in s:
            turn_sign, turn_deg = 0, 0.0
    forward = 1
    if re.search(r"\b(back up|backward|backwards|reverse|back away)\b", s):
        forward = -1
    elif (turn_sign or lateral) and not re.search(
        r"\b(forward|ahead|straight|walk|go|head|move|drive|fly|proceed|continue|toward|towards|to the|down|through|along|into|then|follow|take|enter|cross)\b",
        # ... read without "turn left toward" and without the turn's "until ..." clause ("until you see the door
        # straight ahead" says when the turn ends, not that the robot walks)
        re.sub(r"\buntil\b[^.,;]*", " ", re.sub(r"\b(turn|rotate)\w*\s+(left|right)\s+(toward|towards|to face|to look)", " ", s)
               ).replace("turn", ""),
    ):
        forward = 0
    if re.search(r"\b(turn in place|rotate in place|on the spot|in place|hold still|stay still)\b", s) and not re.search(
        r"\b(walk|go|head|move|drive|fly|follow)\b", s
    ):
        forward = 0
    turn_any = False
    if re.search(r"\b(behind you|turn back|face back|face the opposite)\b", s) and not turn_sign:
        turn_sign, turn_deg, turn_any, forward = 1, 180.0, True, 0
    # "around the pallet on the right" / "steer right around": a passing side, not a net heading change.
    side = pass_side(s)
    if turn_sign and side:
        turn_sign, turn_deg = 0, 0.0
    climb = 0
    if re.search(r"\b(ascend|climb|rise|up to|fly up|go up|gain altitude|higher)\b", s):
        climb = 1
    elif re.search(r"\b(descend|lower|fly down|go down|lose altitude|land)\b", s):
        climb = -1
    if climb and not turn_sign and not re.search(r"\b(forward|ahead|straight|toward|towards|to the|along|through)\b", s):
        forward = 0
    explicit = bool(re.search(r"(\d+(?:\.\d+)?)\s*(?:degrees|degree|deg|°)|\bturn around\b|\b(half a turn|quarter turn|180)\b", s))
    avoid = bool(re.search(r"\b(avoid\w*|around|past|bypass\w*|obstacles?|without hitting|dodg\w*|circumvent\w*|weav\w*|"
                           r"(?:steer|keep|stay)\w* clear|detour\w*)\b", s)) and not (
        turn_deg == 180.0 and "obstacle" not in s and "avoid" not in s and "around the" not in s and "past" not in s
    )
    follow = bool(re.search(r"\b(follow|along|corridor|aisle|hallway|path|route|down the)\b", s))
    stop = not keeps_moving
    distance = None
    d = re.search(r"\b(\d+(?:\.\d+)?|one|two|three|four|five|six|seven|eight|nine|ten|half|a)\s*(?:m|meter|meters|metre|metres)\b",
                  _PAST_DISTANCE.sub(" ", s))  # "stop 2 m beyond it" says where the walk ends past an obstacle, not its length
    if d:
        distance = min(_number(d.group(1)) or 0.0, MAX_DISTANCE_M)
    phase = "middle"
    if turn_sign and forward == 0:
        phase = "throughout"
    elif turn_sign:
        turn_at = re.search(r"\b(turn|rotate|yaw|bank|veer|curve|bear|pivot|left|right)", s)
        move_at = re.search(r"\b(forward|ahead|straight|walk|go|head|move|drive|fly|proceed|continue|follow|down|along)\b", s)
        if re.search(r"\b(at the end|finally|then turn|and turn|before turning)\b", s):
            phase = "end"
        elif turn_at and move_at and turn_at.start() < move_at.start():
            phase = "start"
    target = ""
    t = re.search(r"\b(?:to|toward|towards|reach|at|near|until|before|in front of)\s+(?:the\s+)?([a-z]+(?:\s+[a-z]+)?)", s)
    if t:
        target = t.group(1).strip()
    return Intent(
        forward=forward, lateral=lateral, turn_sign=turn_sign, turn_deg=turn_deg, stop=stop, avoid=avoid,
        pass_side=side if avoid else 0,
        follow_path=follow, climb=climb, distance_m=distance, target=target, turn_phase=phase, turn_explicit=explicit and bool(turn_sign), turn_any=turn_any,
    )
