// Soap film: cube-mapped reflection, Schlick's Fresnel term, thin-film interference;
// premultiplied alpha. SMOKE: a milky, lit, nearly opaque bubble. ID_PASS: world
// position and bubble id, for tests that read back what was drawn.

uniform vec3 u_eye;
uniform vec3 u_center;
uniform float u_radius;
uniform int u_id;
uniform bool u_smoky;
uniform vec3 u_light_dir;

in vec3 v_world;
in vec3 v_normal;
out vec4 f_color;

#ifdef WALLS
uniform sampler2D u_walls;
uniform sampler2D u_wall_flags;   // texel k: 1 where this bubble draws the wall's film
uniform int u_wall_first;
uniform int u_wall_count;
uniform int u_walls_width;
#endif

void main() {
    bool front = gl_FrontFacing;      // the renderer culls: back faces first, then front faces
    bool on_wall = false;
#ifdef WALLS
    for (int k = 0; k < u_wall_count; ++k) {
        int t = u_wall_first + k;
        ivec2 at = ivec2(t % u_walls_width, t / u_walls_width);
        vec4 w = texelFetch(u_walls, at, 0);
        float side = dot(w.xyz, v_world) - w.w;
        if (side > 2e-4 * u_radius) discard;           // beyond a wall: inside the neighbour
        if (side > -2e-4 * u_radius) {
            on_wall = true;
#ifndef ID_PASS
            if (texelFetch(u_wall_flags, at, 0).r < 0.5) discard;   // the neighbour draws it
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
                    u_radius, u_light_dir);
#endif
}
