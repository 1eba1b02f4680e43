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

const float F0 = 0.04;            // normal-incidence reflectance of a soap film
const float FILM_N = 1.33;        // refractive index of soapy water

vec3 film_tint(vec3 x, float cos_i) {
    // interference of a film whose thickness (~0.3-0.9 µm) drifts over the bubble
    vec3 q = (x - u_center) / u_radius;
    float d = 0.38 + 0.12 * sin(2.5 * q.y + 1.5 * sin(2.0 * q.x + 1.0))
                   + 0.04 * sin(4.0 * dot(q, vec3(0.3, 0.5, 0.8)));
    float cos_t = sqrt(1.0 - (1.0 - cos_i * cos_i) / (FILM_N * FILM_N));
    vec3 lambda = vec3(0.65, 0.51, 0.475);             // µm, red green blue
    vec3 phase = 4.0 * 3.14159265 * FILM_N * d * cos_t / lambda;
    return 0.45 + 1.1 * (0.5 - 0.5 * cos(phase));
}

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
    vec3 n = normalize(v_normal);
    vec3 v = normalize(u_eye - v_world);
    if (!front) n = -n;
    float cos_i = clamp(dot(n, v), 0.0, 1.0);
#ifdef SMOKE
    if (u_smoky) {
        // smoke scatters light: a soft lit white, with a little of the room around it
        vec3 nn = front ? n : -n;
        float lambert = 0.5 + 0.5 * dot(nn, normalize(u_light_dir));
        vec3 ambient = environment(nn, 6.0);
        vec3 milk = vec3(0.82, 0.83, 0.85) * (0.35 + 0.65 * lambert) + 0.6 * ambient;
        float alpha = on_wall ? 0.93 : 0.82 + 0.15 * (1.0 - cos_i);
        f_color = vec4(milk * alpha, alpha);
        return;
    }
#endif
    float fresnel = F0 + (1.0 - F0) * pow(1.0 - cos_i, 5.0);
    vec3 r = reflect(-v, n);
    vec3 refl = environment(r, 0.0) * film_tint(v_world, cos_i);
    vec3 h = normalize(normalize(u_light_dir) + v);
    float spec = pow(max(dot(n, h), 0.0), 1500.0) * 1.5;
    float alpha = clamp(fresnel + 0.02, 0.0, 1.0);
    f_color = vec4(refl * fresnel + vec3(spec), alpha);
#endif
}
