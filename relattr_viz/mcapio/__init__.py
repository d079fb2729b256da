"""The project's MCAP files (the formats layer: it knows channel schemas, never a dataset or a
stage). Import each name from the module that defines it:

- :mod:`.schemas` (topics, message types, the metadata record's name), :mod:`.channels` (the
  descriptor channel's metadata) and :mod:`.encoding` (the two profiles' channel specs);
- :mod:`.writer` (:class:`~.writer.SessionWriter`, what convert writes through), with the message
  encoders :mod:`.protobuf` and :mod:`.ros2.encoder`, and :mod:`.output` (an MCAP file or a
  rosbag2 folder, written atomically);
- :mod:`.reader` (:class:`~.reader.SessionReader`, what every later stage reads through), on
  :mod:`.mcap_file` (opening a file safely) and :mod:`.decoding` (either profile's messages);
- :mod:`.ros2` (the rosbag2 folder, CDR and the ENU/NED frames of the ``ros2`` profile).
"""
