# The place class of one frame: the cell of the paper's workspace grid that its pose falls in.
# Written by relattr-viz on the /place_class topic, one message per image frame, stamped with the
# image's time. The grid itself (bounds, cell counts, axis order) is in the bag's relattr_viz
# metadata record (an MCAP metadata record of the .mcap).

std_msgs/Header header

# Row-major cell id, row * cols + col; -1 when the pose lies outside the grid.
int32 class_id
# Grid row (along NCLT x, north) and column (along NCLT y, east); -1 outside the grid.
int32 row
int32 col
# Human label, "r<row>c<col>", or "none".
string label
# Position used for the lookup, in metres of the NCLT local frame (x north, y east), not the map
# frame's ENU axes: the grid is defined in that frame.
float64 x_north
float64 y_east
# Where the image came from: a VPR image's file name, an NCLT frame's Cam<k>/<utime>.tiff.
string source
