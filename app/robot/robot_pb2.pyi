from google.protobuf.internal import containers as _containers
from google.protobuf import descriptor as _descriptor
from google.protobuf import message as _message
from collections.abc import Iterable as _Iterable, Mapping as _Mapping
from typing import ClassVar as _ClassVar, Optional as _Optional, Union as _Union

DESCRIPTOR: _descriptor.FileDescriptor

class Request(_message.Message):
    __slots__ = ()
    def __init__(self) -> None: ...

class Ack(_message.Message):
    __slots__ = ("session_id",)
    SESSION_ID_FIELD_NUMBER: _ClassVar[int]
    session_id: str
    def __init__(self, session_id: _Optional[str] = ...) -> None: ...

class HandshakeRequest(_message.Message):
    __slots__ = ("protocol_version", "client_name")
    PROTOCOL_VERSION_FIELD_NUMBER: _ClassVar[int]
    CLIENT_NAME_FIELD_NUMBER: _ClassVar[int]
    protocol_version: int
    client_name: str
    def __init__(self, protocol_version: _Optional[int] = ..., client_name: _Optional[str] = ...) -> None: ...

class Element(_message.Message):
    __slots__ = ("name", "index", "closed", "open")
    NAME_FIELD_NUMBER: _ClassVar[int]
    INDEX_FIELD_NUMBER: _ClassVar[int]
    CLOSED_FIELD_NUMBER: _ClassVar[int]
    OPEN_FIELD_NUMBER: _ClassVar[int]
    name: str
    index: int
    closed: float
    open: float
    def __init__(self, name: _Optional[str] = ..., index: _Optional[int] = ..., closed: _Optional[float] = ..., open: _Optional[float] = ...) -> None: ...

class HandshakeReply(_message.Message):
    __slots__ = ("protocol_version", "robot_id", "session_id", "observation_dim", "action_low", "action_high", "elements", "control_rate_hz", "paced", "simulated", "state_layout", "lease_timeout_s")
    PROTOCOL_VERSION_FIELD_NUMBER: _ClassVar[int]
    ROBOT_ID_FIELD_NUMBER: _ClassVar[int]
    SESSION_ID_FIELD_NUMBER: _ClassVar[int]
    OBSERVATION_DIM_FIELD_NUMBER: _ClassVar[int]
    ACTION_LOW_FIELD_NUMBER: _ClassVar[int]
    ACTION_HIGH_FIELD_NUMBER: _ClassVar[int]
    ELEMENTS_FIELD_NUMBER: _ClassVar[int]
    CONTROL_RATE_HZ_FIELD_NUMBER: _ClassVar[int]
    PACED_FIELD_NUMBER: _ClassVar[int]
    SIMULATED_FIELD_NUMBER: _ClassVar[int]
    STATE_LAYOUT_FIELD_NUMBER: _ClassVar[int]
    LEASE_TIMEOUT_S_FIELD_NUMBER: _ClassVar[int]
    protocol_version: int
    robot_id: str
    session_id: str
    observation_dim: int
    action_low: _containers.RepeatedScalarFieldContainer[float]
    action_high: _containers.RepeatedScalarFieldContainer[float]
    elements: _containers.RepeatedCompositeFieldContainer[Element]
    control_rate_hz: float
    paced: bool
    simulated: bool
    state_layout: str
    lease_timeout_s: float
    def __init__(self, protocol_version: _Optional[int] = ..., robot_id: _Optional[str] = ..., session_id: _Optional[str] = ..., observation_dim: _Optional[int] = ..., action_low: _Optional[_Iterable[float]] = ..., action_high: _Optional[_Iterable[float]] = ..., elements: _Optional[_Iterable[_Union[Element, _Mapping]]] = ..., control_rate_hz: _Optional[float] = ..., paced: _Optional[bool] = ..., simulated: _Optional[bool] = ..., state_layout: _Optional[str] = ..., lease_timeout_s: _Optional[float] = ...) -> None: ...

class AcquireRequest(_message.Message):
    __slots__ = ("client_name",)
    CLIENT_NAME_FIELD_NUMBER: _ClassVar[int]
    client_name: str
    def __init__(self, client_name: _Optional[str] = ...) -> None: ...

class AcquireReply(_message.Message):
    __slots__ = ("session_id", "lease_id")
    SESSION_ID_FIELD_NUMBER: _ClassVar[int]
    LEASE_ID_FIELD_NUMBER: _ClassVar[int]
    session_id: str
    lease_id: str
    def __init__(self, session_id: _Optional[str] = ..., lease_id: _Optional[str] = ...) -> None: ...

class State(_message.Message):
    __slots__ = ("session_id", "state")
    SESSION_ID_FIELD_NUMBER: _ClassVar[int]
    STATE_FIELD_NUMBER: _ClassVar[int]
    session_id: str
    state: _containers.RepeatedScalarFieldContainer[float]
    def __init__(self, session_id: _Optional[str] = ..., state: _Optional[_Iterable[float]] = ...) -> None: ...

class ActRequest(_message.Message):
    __slots__ = ("action",)
    ACTION_FIELD_NUMBER: _ClassVar[int]
    action: _containers.RepeatedScalarFieldContainer[float]
    def __init__(self, action: _Optional[_Iterable[float]] = ...) -> None: ...

class HomeReply(_message.Message):
    __slots__ = ("session_id", "state", "ticks")
    SESSION_ID_FIELD_NUMBER: _ClassVar[int]
    STATE_FIELD_NUMBER: _ClassVar[int]
    TICKS_FIELD_NUMBER: _ClassVar[int]
    session_id: str
    state: _containers.RepeatedScalarFieldContainer[float]
    ticks: int
    def __init__(self, session_id: _Optional[str] = ..., state: _Optional[_Iterable[float]] = ..., ticks: _Optional[int] = ...) -> None: ...

class ArrangeRequest(_message.Message):
    __slots__ = ("goal_state", "seed")
    GOAL_STATE_FIELD_NUMBER: _ClassVar[int]
    SEED_FIELD_NUMBER: _ClassVar[int]
    goal_state: int
    seed: int
    def __init__(self, goal_state: _Optional[int] = ..., seed: _Optional[int] = ...) -> None: ...

class StatusReply(_message.Message):
    __slots__ = ("session_id", "robot_id", "steps", "clipped", "holds", "lease_expiries", "holder", "lease_age_s", "uptime_s")
    SESSION_ID_FIELD_NUMBER: _ClassVar[int]
    ROBOT_ID_FIELD_NUMBER: _ClassVar[int]
    STEPS_FIELD_NUMBER: _ClassVar[int]
    CLIPPED_FIELD_NUMBER: _ClassVar[int]
    HOLDS_FIELD_NUMBER: _ClassVar[int]
    LEASE_EXPIRIES_FIELD_NUMBER: _ClassVar[int]
    HOLDER_FIELD_NUMBER: _ClassVar[int]
    LEASE_AGE_S_FIELD_NUMBER: _ClassVar[int]
    UPTIME_S_FIELD_NUMBER: _ClassVar[int]
    session_id: str
    robot_id: str
    steps: int
    clipped: int
    holds: int
    lease_expiries: int
    holder: str
    lease_age_s: float
    uptime_s: float
    def __init__(self, session_id: _Optional[str] = ..., robot_id: _Optional[str] = ..., steps: _Optional[int] = ..., clipped: _Optional[int] = ..., holds: _Optional[int] = ..., lease_expiries: _Optional[int] = ..., holder: _Optional[str] = ..., lease_age_s: _Optional[float] = ..., uptime_s: _Optional[float] = ...) -> None: ...
