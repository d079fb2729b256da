import datetime

from google.protobuf import timestamp_pb2 as _timestamp_pb2
from google.protobuf.internal import containers as _containers
from google.protobuf import descriptor as _descriptor
from google.protobuf import message as _message
from collections.abc import Iterable as _Iterable, Mapping as _Mapping
from typing import ClassVar as _ClassVar, Optional as _Optional, Union as _Union

DESCRIPTOR: _descriptor.FileDescriptor

class FrameDescriptor(_message.Message):
    __slots__ = ("timestamp", "attribute_scores", "absolute_attributes", "feature_f16", "feature_dim")
    TIMESTAMP_FIELD_NUMBER: _ClassVar[int]
    ATTRIBUTE_SCORES_FIELD_NUMBER: _ClassVar[int]
    ABSOLUTE_ATTRIBUTES_FIELD_NUMBER: _ClassVar[int]
    FEATURE_F16_FIELD_NUMBER: _ClassVar[int]
    FEATURE_DIM_FIELD_NUMBER: _ClassVar[int]
    timestamp: _timestamp_pb2.Timestamp
    attribute_scores: _containers.RepeatedScalarFieldContainer[float]
    absolute_attributes: _containers.RepeatedScalarFieldContainer[float]
    feature_f16: bytes
    feature_dim: int
    def __init__(self, timestamp: _Optional[_Union[datetime.datetime, _timestamp_pb2.Timestamp, _Mapping]] = ..., attribute_scores: _Optional[_Iterable[float]] = ..., absolute_attributes: _Optional[_Iterable[float]] = ..., feature_f16: _Optional[bytes] = ..., feature_dim: _Optional[int] = ...) -> None: ...
