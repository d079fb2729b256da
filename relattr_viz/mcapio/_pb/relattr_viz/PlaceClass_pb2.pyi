import datetime

from google.protobuf import timestamp_pb2 as _timestamp_pb2
from google.protobuf import descriptor as _descriptor
from google.protobuf import message as _message
from collections.abc import Mapping as _Mapping
from typing import ClassVar as _ClassVar, Optional as _Optional, Union as _Union

DESCRIPTOR: _descriptor.FileDescriptor

class PlaceClass(_message.Message):
    __slots__ = ("timestamp", "class_id", "row", "col", "label", "x_north", "y_east", "source")
    TIMESTAMP_FIELD_NUMBER: _ClassVar[int]
    CLASS_ID_FIELD_NUMBER: _ClassVar[int]
    ROW_FIELD_NUMBER: _ClassVar[int]
    COL_FIELD_NUMBER: _ClassVar[int]
    LABEL_FIELD_NUMBER: _ClassVar[int]
    X_NORTH_FIELD_NUMBER: _ClassVar[int]
    Y_EAST_FIELD_NUMBER: _ClassVar[int]
    SOURCE_FIELD_NUMBER: _ClassVar[int]
    timestamp: _timestamp_pb2.Timestamp
    class_id: int
    row: int
    col: int
    label: str
    x_north: float
    y_east: float
    source: str
    def __init__(self, timestamp: _Optional[_Union[datetime.datetime, _timestamp_pb2.Timestamp, _Mapping]] = ..., class_id: _Optional[int] = ..., row: _Optional[int] = ..., col: _Optional[int] = ..., label: _Optional[str] = ..., x_north: _Optional[float] = ..., y_east: _Optional[float] = ..., source: _Optional[str] = ...) -> None: ...
