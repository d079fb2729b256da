# The place ids of one frame that define its whole-database positives, where the dataset defines
# them by place rather than by position (the bag's relattr_viz metadata record says which:
# positives is "place" or "list"; the ids index its places list). Written by relattr-viz on the
# /positives topic, one message per image frame, stamped with the image's time; absent from bags
# whose positives are by radius (real positions).

std_msgs/Header header

# The frame's place ids, ascending: a database frame's own place; a query's place ("place"), or
# every correct reference of its ground-truth list ("list"). A database frame is a positive of a
# query when they share an id.
int32[] place_ids
