// One bubble: a unit sphere scaled to the bubble, its vertices moved onto its walls
// (thesis 4.11-4.12): for every wall n·x = delta of the bubble, lambda = delta - n·x,
// and if lambda < 0 then x += lambda n.

uniform mat4 u_viewproj;
uniform vec3 u_center;
uniform float u_radius;

in vec3 in_unit;          // vertex of the unit sphere

out vec3 v_world;
out vec3 v_normal;

#ifdef WALLS
uniform int u_wall_first;     // this bubble's walls are [first, first + count) (walls.glsl)
uniform int u_wall_count;
#endif

void main() {
    vec3 x = u_center + u_radius * in_unit;
    vec3 normal = in_unit;
#ifdef WALLS
    // two sweeps: projecting onto one wall can push a vertex past an earlier one
    for (int sweep = 0; sweep < 2; ++sweep) {
        for (int k = 0; k < u_wall_count; ++k) {
            vec4 w = wall_plane(u_wall_first + k);
            float lambda = w.w - dot(w.xyz, x);
            if (lambda < 0.0) {
                x += lambda * w.xyz;
                normal = w.xyz;
            }
        }
    }
#endif
    v_world = x;
    v_normal = normal;
    gl_Position = u_viewproj * vec4(x, 1.0);
}
