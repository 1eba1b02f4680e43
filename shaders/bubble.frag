// Soap film: cube-mapped reflection, Schlick's Fresnel term, thin-film interference;
// premultiplied alpha. SMOKE: a milky, lit, nearly opaque bubble. ID_PASS: world
// position and bubble id, for tests that read back what was drawn.

uniform vec3 u_eye;
uniform vec3 u_center;
uniform float u_radius;
uniform int u_id;
uniform bool u_smoky;
uniform vec3 u_light_dir;
#ifdef FILM
uniform float u_film_thickness;   // this bubble's film, nm at its bottom at t = 0
#else
const float u_film_thickness = 0.0;
#endif

in vec3 v_world;
in vec3 v_normal;
out vec4 f_color;

#ifdef WALLS
uniform int u_wall_first;         // this bubble's walls (walls.glsl)
uniform int u_wall_count;
#endif

void main() {
    bool front = gl_FrontFacing;      // the renderer culls: back faces first, then front faces
    bool on_wall = false;
#ifdef WALLS
    for (int k = 0; k < u_wall_count; ++k) {
        vec4 w = wall_plane(u_wall_first + k);
        float side = dot(w.xyz, v_world) - w.w;
        if (side > 2e-4 * u_radius) discard;           // beyond a wall: inside the neighbour
        if (side > -2e-4 * u_radius) {
            on_wall = true;
#ifndef ID_PASS
            if (!wall_drawn(u_wall_first + k)) discard;   // the neighbour draws it
#endif
        }
    }
#endif
#ifdef ID_PASS
    f_color = vec4(v_world, float(u_id + 1));
    return;
#elif defined(WIREFRAME)
    // premultiplied: wall edges orange, sphere edges blue, smoky bubbles white
    f_color = u_smoky ? vec4(0.8, 0.8, 0.8, 0.8) : (on_wall ? vec4(0.9, 0.6, 0.2, 0.9)
                                                           : vec4(0.2, 0.36, 0.6, 0.6));
    return;
#else
    f_color = shade(v_world, normalize(v_normal), front, on_wall, u_smoky, u_eye, u_center,
                    u_radius, u_light_dir, u_film_thickness);
#endif
}
