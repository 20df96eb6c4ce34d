"""The CiA 402 (IEC 61800-7-201) drive state machine as pure functions.

Statusword 0x6041 bits 0..6 name the state (``x`` = don't care)::

    state                   mask   value   bits 6..0
    NOT_READY_TO_SWITCH_ON  0x4F   0x00    0xx 0000
    SWITCH_ON_DISABLED      0x4F   0x40    1xx 0000
    READY_TO_SWITCH_ON      0x6F   0x21    01x 0001
    SWITCHED_ON             0x6F   0x23    01x 0011
    OPERATION_ENABLED       0x6F   0x27    01x 0111
    QUICK_STOP_ACTIVE       0x6F   0x07    00x 0111
    FAULT_REACTION_ACTIVE   0x4F   0x0F    0xx 1111
    FAULT                   0x4F   0x08    0xx 1000

Controlword 0x6040 commands (bit 7 fault reset, 3 enable operation, 2 quick stop
(active low), 1 enable voltage, 0 switch on), in order of precedence::

    FAULT_RESET       bit 7 rising edge            0x80
    DISABLE_VOLTAGE   bit 1 = 0                    0x00
    QUICK_STOP        bits 2,1 = 0,1               0x02
    SHUTDOWN          bits 2,1,0 = 1,1,0           0x06
    SWITCH_ON         bits 3,2,1,0 = 0,1,1,1       0x07 (also 'disable operation')
    ENABLE_OPERATION  bits 3,2,1,0 = 1,1,1,1       0x0F

Transitions (numbers as in the standard): 1 NOT_READY -> SWITCH_ON_DISABLED and
14 FAULT_REACTION_ACTIVE -> FAULT are automatic; 13 (any -> FAULT_REACTION_ACTIVE on
a fault) is the drive's own event, not a controlword. READY_TO_SWITCH_ON with
ENABLE_OPERATION takes transition 3 and, at the next evaluation, 4. Quick stop is
modelled with quick-stop option codes 5..8 (stay in QUICK_STOP_ACTIVE until
DISABLE_VOLTAGE, 12, or ENABLE_OPERATION, 16).
"""
from __future__ import annotations

import enum
from collections import deque
from functools import lru_cache


class State(enum.Enum):
    """The eight CiA 402 states (value: the name the standard prints)."""

    NOT_READY_TO_SWITCH_ON = 'Not ready to switch on'
    SWITCH_ON_DISABLED = 'Switch on disabled'
    READY_TO_SWITCH_ON = 'Ready to switch on'
    SWITCHED_ON = 'Switched on'
    OPERATION_ENABLED = 'Operation enabled'
    QUICK_STOP_ACTIVE = 'Quick stop active'
    FAULT_REACTION_ACTIVE = 'Fault reaction active'
    FAULT = 'Fault'


class Command(enum.Enum):
    """Controlword commands, in the order :func:`next_controlword` prefers them on ties."""

    DISABLE_VOLTAGE = 0x00
    QUICK_STOP = 0x02
    SHUTDOWN = 0x06
    SWITCH_ON = 0x07
    ENABLE_OPERATION = 0x0F
    FAULT_RESET = 0x80


S = State
STATUSWORD_MASKS: dict[State, tuple[int, int]] = {
    S.NOT_READY_TO_SWITCH_ON: (0x4F, 0x00),
    S.SWITCH_ON_DISABLED: (0x4F, 0x40),
    S.READY_TO_SWITCH_ON: (0x6F, 0x21),
    S.SWITCHED_ON: (0x6F, 0x23),
    S.OPERATION_ENABLED: (0x6F, 0x27),
    S.QUICK_STOP_ACTIVE: (0x6F, 0x07),
    S.FAULT_REACTION_ACTIVE: (0x4F, 0x0F),
    S.FAULT: (0x4F, 0x08),
}

SW_FAULT = 1 << 3
SW_VOLTAGE_ENABLED = 1 << 4
SW_QUICK_STOP = 1 << 5        # 0 = quick stop active
SW_WARNING = 1 << 7
SW_REMOTE = 1 << 9            # controlword is processed
CW_FAULT_RESET = 1 << 7

_AUTOMATIC = {S.NOT_READY_TO_SWITCH_ON: S.SWITCH_ON_DISABLED,     # 1
              S.FAULT_REACTION_ACTIVE: S.FAULT}                   # 14

C = Command
TRANSITIONS: dict[tuple[State, Command], State] = {
    (S.SWITCH_ON_DISABLED, C.SHUTDOWN): S.READY_TO_SWITCH_ON,       # 2
    (S.READY_TO_SWITCH_ON, C.SWITCH_ON): S.SWITCHED_ON,             # 3
    (S.READY_TO_SWITCH_ON, C.ENABLE_OPERATION): S.SWITCHED_ON,      # 3, then 4
    (S.SWITCHED_ON, C.ENABLE_OPERATION): S.OPERATION_ENABLED,       # 4
    (S.OPERATION_ENABLED, C.SWITCH_ON): S.SWITCHED_ON,              # 5
    (S.SWITCHED_ON, C.SHUTDOWN): S.READY_TO_SWITCH_ON,              # 6
    (S.READY_TO_SWITCH_ON, C.DISABLE_VOLTAGE): S.SWITCH_ON_DISABLED,  # 7
    (S.READY_TO_SWITCH_ON, C.QUICK_STOP): S.SWITCH_ON_DISABLED,     # 7
    (S.OPERATION_ENABLED, C.SHUTDOWN): S.READY_TO_SWITCH_ON,        # 8
    (S.OPERATION_ENABLED, C.DISABLE_VOLTAGE): S.SWITCH_ON_DISABLED,  # 9
    (S.SWITCHED_ON, C.DISABLE_VOLTAGE): S.SWITCH_ON_DISABLED,       # 10
    (S.SWITCHED_ON, C.QUICK_STOP): S.SWITCH_ON_DISABLED,            # 10
    (S.OPERATION_ENABLED, C.QUICK_STOP): S.QUICK_STOP_ACTIVE,       # 11
    (S.QUICK_STOP_ACTIVE, C.DISABLE_VOLTAGE): S.SWITCH_ON_DISABLED,  # 12
    (S.FAULT, C.FAULT_RESET): S.SWITCH_ON_DISABLED,                 # 15
    (S.QUICK_STOP_ACTIVE, C.ENABLE_OPERATION): S.OPERATION_ENABLED,  # 16
}
"""Controlword transitions ``(state, command) -> state``; pairs not listed keep the state."""

HOLD: dict[State, Command] = {
    S.NOT_READY_TO_SWITCH_ON: C.DISABLE_VOLTAGE,
    S.SWITCH_ON_DISABLED: C.DISABLE_VOLTAGE,
    S.READY_TO_SWITCH_ON: C.SHUTDOWN,
    S.SWITCHED_ON: C.SWITCH_ON,
    S.OPERATION_ENABLED: C.ENABLE_OPERATION,
    S.QUICK_STOP_ACTIVE: C.QUICK_STOP,
    S.FAULT_REACTION_ACTIVE: C.DISABLE_VOLTAGE,
    S.FAULT: C.DISABLE_VOLTAGE,
}
"""The command that keeps a drive in each state."""


def decode_state(statusword: int) -> State:
    """The CiA 402 state the statusword reports; ValueError if bits 0..6 name none."""
    for state, (mask, value) in STATUSWORD_MASKS.items():
        if statusword & mask == value:
            return state
    raise ValueError(f'statusword 0x{statusword:04X} matches no CiA 402 state')


def encode_statusword(state: State, warning: bool = False) -> int:
    """A statusword a drive in ``state`` reports: the state bits, voltage enabled where
    power is on, quick stop (bit 5, active low) where not quick-stopping, remote (bit 9)
    and optionally warning (bit 7)."""
    word = STATUSWORD_MASKS[state][1] | SW_REMOTE
    if state in (S.READY_TO_SWITCH_ON, S.SWITCHED_ON, S.OPERATION_ENABLED,
                 S.QUICK_STOP_ACTIVE, S.FAULT_REACTION_ACTIVE):
        word |= SW_VOLTAGE_ENABLED
    return word | (SW_WARNING if warning else 0)


def decode_command(controlword: int, previous_controlword: int = 0) -> Command:
    """The command a drive reads from ``controlword`` (fault reset needs the 0 -> 1 edge of
    bit 7 against ``previous_controlword``; a held bit 7 is ignored)."""
    if controlword & CW_FAULT_RESET and not previous_controlword & CW_FAULT_RESET:
        return C.FAULT_RESET
    if not controlword & 0x02:
        return C.DISABLE_VOLTAGE
    if not controlword & 0x04:
        return C.QUICK_STOP
    if not controlword & 0x01:
        return C.SHUTDOWN
    return C.ENABLE_OPERATION if controlword & 0x08 else C.SWITCH_ON


def drive_transition(state: State, controlword: int, previous_controlword: int = 0) -> State:
    """The state a drive in ``state`` moves to when it evaluates ``controlword``.

    Automatic transitions (1, 14) happen whatever the controlword; the others follow
    :data:`TRANSITIONS`; anything else leaves the state unchanged.
    """
    if state in _AUTOMATIC:
        return _AUTOMATIC[state]
    return TRANSITIONS.get((state, decode_command(controlword, previous_controlword)), state)


@lru_cache(maxsize=None)
def _first_command(current: State, target: State) -> Command | None:
    """First command of the shortest command path ``current -> target`` (BFS over
    :func:`drive_transition`, ties broken by the order of :class:`Command`)."""
    first: dict[State, Command] = {}
    queue = deque([current])
    while queue:
        state = queue.popleft()
        for command in Command:
            nxt = drive_transition(state, command.value, 0)
            if nxt != current and nxt not in first:
                first[nxt] = first.get(state, command)
                if nxt == target:
                    return first[nxt]
                queue.append(nxt)
    return None


def next_controlword(current_state: State, target_state: State = S.OPERATION_ENABLED,
                     previous_controlword: int = 0) -> int:
    """Controlword to send to a drive in ``current_state`` to walk it towards ``target_state``.

    In the target state it is the command that holds it (:data:`HOLD`). A fault reset
    needs a rising edge of bit 7: if ``previous_controlword`` already has bit 7 set,
    0x00 is returned first. ValueError if no controlword reaches the target (e.g. FAULT).
    """
    if current_state == target_state:
        return HOLD[current_state].value
    command = _first_command(current_state, target_state)
    if command is None:
        raise ValueError(f'no controlword leads from {current_state.name} to {target_state.name}')
    if command is C.FAULT_RESET and previous_controlword & CW_FAULT_RESET:
        return C.DISABLE_VOLTAGE.value
    return command.value
