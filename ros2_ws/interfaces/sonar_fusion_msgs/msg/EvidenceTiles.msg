# A robot's fusion evidence, the tiles of it that changed since its previous message (or all of its
# tiles that hold evidence, when full_state is true). Tiles carry absolute values (the robot's state
# of those cells, not increments), so applying a tile twice changes nothing.
#
# header.stamp: when it was sent; header.frame_id: the shared frame the grid is in (map).
std_msgs/Header header

string robot                 # the robot's id (its namespace, e.g. /robot1)
string rule                  # fuzzy_max, fuzzy_dombi, bayes, dempster_shafer
float64 dombi_lambda         # the Dombi lambda (only meaningful for fuzzy_dombi)

uint64 session               # the publisher's run (changes when the mapper restarts)
uint64 sequence              # 1, 2, ... per session, one per message on the topic
bool full_state              # true: drop what was held of this robot, these tiles are all of it

# The robot's grid: width x height cells of resolution m, cell (0, 0)'s corner at origin.
float64 resolution
uint32 width
uint32 height
float64 origin_x
float64 origin_y

# Tile (r, c) covers the grid's cells whose lattice offsets from (lattice_x, lattice_y), in cells,
# fall in [r * tile_size, (r + 1) * tile_size) (rows, y) x [c * tile_size, (c + 1) * tile_size)
# (columns, x), clipped to the grid. The lattice origin lies on the grid's lattice.
float64 lattice_x
float64 lattice_y
uint32 tile_size

# The evidence layers each cell has: fuzzy_max E, O; fuzzy_dombi T_E, T_O; bayes L + log Q;
# dempster_shafer the three log commonalities (pending products folded in).
uint32 layers

int32[] tile_rows
int32[] tile_cols
# Per tile, in the order of tile_rows: its clipped block of h x w cells, row-major;
# state holds layers blocks per tile (layer-major), count and visits one each.
# ENCODING_RAW: in state, count and visits; ENCODING_ZLIB: packed is the zlib stream of those three
# arrays' bytes one after the other (little-endian float64, int32, int32), and they are empty.
uint8 ENCODING_RAW=0
uint8 ENCODING_ZLIB=1
uint8 encoding
float64[] state
int32[] count
int32[] visits
uint8[] packed
