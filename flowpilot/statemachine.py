"""Transition tables: flowpilot's state machines (the companion's mission phases; the simulator's
vehicle phase, RTL stages, mission transfers, lockstep pacing) are data, and a move the table does
not list raises :class:`IllegalTransition` naming the machine, the state and the event (as h11's
``_state``)."""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum
from types import MappingProxyType
from typing import Mapping


class IllegalTransition(RuntimeError):
    """A state machine was asked for a move its table does not allow."""

    def __init__(self, machine: str, state: Enum, event: Enum) -> None:
        super().__init__(f"{machine}: event {event.name} is not allowed in state {state.name}")
        self.machine = machine
        self.state = state
        self.event = event


@dataclass(frozen=True)
class TransitionTable:
    """``moves[(state, event)] -> next state``."""

    name: str
    moves: Mapping[tuple[Enum, Enum], Enum]

    def __post_init__(self) -> None:
        object.__setattr__(self, "moves", MappingProxyType(dict(self.moves)))

    def next(self, state: Enum, event: Enum) -> Enum:
        """The state after ``event`` in ``state``; raises IllegalTransition if not allowed."""
        try:
            return self.moves[(state, event)]
        except KeyError:
            raise IllegalTransition(self.name, state, event) from None

    def allows(self, state: Enum, event: Enum) -> bool:
        return (state, event) in self.moves
