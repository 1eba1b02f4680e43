// The walls of all bubbles of a frame, one array: entry k is a plane (n.xyz, delta) with
// the bubble's cell on n·x <= delta, and its info: a flag, 1 where this bubble draws the
// wall's film (0: the neighbour draws it), the wall's curvature kappa, 1/m, > 0 where
// it bulges into this bubble, < 0 where away, and the squared radius of the circle in
// the wall's plane that its sphere passes through (CURVED). A bubble's walls are entries
// [first, first + count).
#ifdef WALL_BUFFER
// GL 4.3+: storage buffers, read as plain memory (cheaper than texelFetch on llvmpipe)
layout(std430, binding = 0) readonly buffer WallPlanes { vec4 wall_planes[]; };
layout(std430, binding = 1) readonly buffer WallInfos { vec4 wall_infos[]; };
vec4 wall_plane(int k) { return wall_planes[k]; }
vec4 wall_info(int k) { return wall_infos[k]; }
#else
// GL 3.3: the same arrays as rows of float textures
uniform sampler2D u_walls;
uniform sampler2D u_wall_infos;
uniform int u_walls_width;
ivec2 wall_texel(int k) { return ivec2(k % u_walls_width, k / u_walls_width); }
vec4 wall_plane(int k) { return texelFetch(u_walls, wall_texel(k), 0); }
vec4 wall_info(int k) { return texelFetch(u_wall_infos, wall_texel(k), 0); }
#endif
bool wall_drawn(int k) { return wall_info(k).x > 0.5; }

#ifdef CURVED
// The sphere of a curved wall k (walls/cells.py): it passes through the circle of
// squared radius rim2 about the point of the wall's plane nearest this bubble's centre,
// with radius 1/|kappa|, its centre beyond the plane where kappa > 0 (the wall bulges into
// this bubble) and on this side where kappa < 0. Returns false where the wall is too flat
// to matter.
const float FLAT_ENOUGH = 1e-3;      // kappa rim below this: the bulge is < 5e-4 rim
bool wall_sphere(int k, vec3 centre, out vec3 c, out float rw) {
    vec4 w = wall_plane(k);
    vec4 info = wall_info(k);
    float kappa = info.y, rim2 = info.z;
    if (abs(kappa) * sqrt(rim2) < FLAT_ENOUGH) return false;
    float h = w.w - dot(w.xyz, centre);             // the plane's distance from the centre
    rw = 1.0 / abs(kappa);
    float along = sqrt(max(rw * rw - rim2, 0.0));
    c = centre + h * w.xyz + sign(kappa) * along * w.xyz;
    return true;
}
#endif
