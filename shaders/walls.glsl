// The walls of all bubbles of a frame, one array: entry k is a plane (n.xyz, delta) with
// the bubble's cell on n·x <= delta, and a flag, 1 where this bubble draws the wall's film
// (0: the neighbour draws it). A bubble's walls are entries [first, first + count).
#ifdef WALL_BUFFER
// GL 4.3+: storage buffers, read as plain memory (cheaper than texelFetch on llvmpipe)
layout(std430, binding = 0) readonly buffer WallPlanes { vec4 wall_planes[]; };
layout(std430, binding = 1) readonly buffer WallFlags { float wall_flags[]; };
vec4 wall_plane(int k) { return wall_planes[k]; }
bool wall_drawn(int k) { return wall_flags[k] > 0.5; }
#else
// GL 3.3: the same arrays as rows of float textures
uniform sampler2D u_walls;
uniform sampler2D u_wall_flags;
uniform int u_walls_width;
ivec2 wall_texel(int k) { return ivec2(k % u_walls_width, k / u_walls_width); }
vec4 wall_plane(int k) { return texelFetch(u_walls, wall_texel(k), 0); }
bool wall_drawn(int k) { return texelFetch(u_wall_flags, wall_texel(k), 0).r > 0.5; }
#endif
