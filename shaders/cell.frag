// The exact surface of a bubble's cell along the pixel's ray: enter at the latest of the
// sphere's and the walls' entries, leave at the earliest exit (a convex set). The exit
// point is the back of the film, the entry point its front. The sphere's silhouette is
// anti-aliased analytically (coverage from the ray's distance to the centre, in pixels).
// CURVED: a wall bulging away from the bubble bounds it by its sphere instead of its
// plane (the cell stays convex); one bulging into it also cuts away what lies inside its
// sphere: where the ray would cross that lens and come back into the cell (near the
// rim of the face, seen edge on), the cell ends where the ray enters the lens.
// SMOKE: a smoky cell holds a medium (v_info.z: its extinction, 1/m; v_info.w: its
// colour, packed): the light of what lies behind it is dimmed by Beer-Lambert over the
// ray's path through the cell, and light is scattered in along that path (single
// scattering, Henyey-Greenstein) from the room and from the key light, itself dimmed by
// the smoke between each point and the cell's surface towards the light.

uniform mat4 u_viewproj;
uniform vec3 u_eye;
uniform vec3 u_light_dir;
uniform float u_pixel_angle;      // world size of a pixel at unit distance
#ifdef PLATEAU
uniform float u_border;           // Plateau border radius / bubble radius (render.liquid_fraction)
#endif

in vec3 v_world;
flat in vec3 v_center;
flat in float v_radius;
flat in vec4 v_info;
flat in float v_id;
flat in float v_film;
out vec4 f_color;

#ifdef PLATEAU
// How far the point x of the cell's surface lies from the nearest edge of its face: where
// walls meet each other or the bubble's free surface, which is where the liquid collects
// in a Plateau border. hit: the wall x lies on, or < 0 on the free surface.
float edge_distance(vec3 x, int hit) {
    float e = 1e30;
#ifdef WALLS
    int first = int(v_info.x + 0.5), count = int(v_info.y + 0.5);
    for (int t = first; t < first + count; ++t) {
        if (t == hit) continue;
        vec4 w = wall_plane(t);
        e = min(e, w.w - dot(w.xyz, x));              // to the line where wall t cuts in
    }
    if (hit >= 0) {
        // to the rim of this wall's disk, where it meets the sphere (in its plane)
        vec4 w = wall_plane(hit);
        float h = w.w - dot(w.xyz, v_center);
        float rho = sqrt(max(v_radius * v_radius - h * h, 1e-12));
        vec3 o = x - v_center;
        e = min(e, (v_radius * v_radius - dot(o, o)) / (2.0 * rho));
    }
#endif
    return max(e, 0.0);
}

// A Plateau border over the film at x: a liquid channel of radius u_border * radius whose
// concave faces show a dark core (light through it is bent away from the eye) and bright
// rims (the room reflected off their curved flanks); premultiplied, to go over the film.
vec4 plateau_border(vec3 x, int hit, vec3 d) {
    float width = u_border * v_radius;
    float b = edge_distance(x, hit) / max(width, 1e-9);        // 0 on the edge, 1 at its side
    if (b >= 1.0) return vec4(0.0);
    float core = exp(-b * b / 0.09);
    float rim = exp(-(b - 0.6) * (b - 0.6) / 0.03);
    vec3 room = environment(reflect(d, normalize(x - v_center)), 1.0);
    vec3 colour = 0.9 * rim * room + 0.02 * core * room;
    float alpha = clamp(0.7 * core + 0.45 * rim, 0.0, 0.95);
    return vec4(colour, alpha);
}
#endif

vec4 surface(float th, int hit, bool facing, vec3 d, float coverage, out vec3 x) {
    // premultiplied colour of the cell's surface at ray parameter th (hit: wall entry or < 0)
    x = u_eye + th * d;
    vec3 n_out = (x - v_center) / v_radius;
    bool on_wall = hit >= 0;
#ifdef WALLS
    if (on_wall) {
        n_out = wall_plane(hit).xyz;
#ifdef CURVED
        vec3 c; float rw;
        float kappa = wall_info(hit).y;
        if (wall_sphere(hit, v_center, c, rw))
            n_out = (kappa < 0.0 ? 1.0 : -1.0) * (x - c) / rw;   // outward from the cell
#endif
#ifndef ID_PASS
        if (!wall_drawn(hit)) return vec4(0.0);   // the neighbour draws it
#endif
    }
#endif
#ifdef ID_PASS
    return vec4(1.0);
#else
    // a smoky cell's film is a film like any other: the smoke is the medium inside it
    vec4 c = shade(x, normalize(n_out), facing, on_wall, false, u_eye, v_center,
                   v_radius, u_light_dir, v_film);
#ifdef PLATEAU
    vec4 border = plateau_border(x, hit, d);
    c = border + (1.0 - border.a) * c;
#endif
    return c * (on_wall ? 1.0 : coverage);
#endif
}

#ifdef SMOKE
const float SMOKE_G = 0.35;           // Henyey-Greenstein asymmetry: smoke scatters forward
const int SMOKE_SAMPLES = 6;          // points along the ray where the key light is traced
const float KEY_LIGHT = 1.0;          // radiance of the key light (the room's is its blurred environment)

vec3 unpack_colour(float code) {
    float v = floor(code + 0.5);
    return vec3(floor(v / 65536.0), mod(floor(v / 256.0), 256.0), mod(v, 256.0)) / 255.0;
}

// how far from x, towards l, the cell ends (its sphere or a wall's plane)
float exit_distance(vec3 x, vec3 l) {
    vec3 o = x - v_center;
    float b = dot(o, l);
    float far = -b + sqrt(max(b * b - dot(o, o) + v_radius * v_radius, 0.0));
#ifdef WALLS
    int first = int(v_info.x + 0.5), count = int(v_info.y + 0.5);
    for (int t = first; t < first + count; ++t) {
        vec4 w = wall_plane(t);
        float along = dot(w.xyz, l);
        if (along > 1e-6) far = min(far, (w.w - dot(w.xyz, x)) / along);
    }
#endif
    return max(far, 0.0);
}

// the medium between ray parameters ta and tb: premultiplied in-scattered light, and
// alpha = 1 - transmittance
vec4 smoke_medium(float ta, float tb, vec3 d) {
    float sigma = v_info.z;
    vec3 albedo = unpack_colour(v_info.w);
    float path = max(tb - ta, 0.0);
    float transmit = exp(-sigma * path);
    vec3 l = normalize(u_light_dir);
    float mu = dot(d, l);              // the key light comes from l: scattered towards -d
    float g2 = SMOKE_G * SMOKE_G;
    float phase = (1.0 - g2) / (4.0 * 3.14159265 * pow(1.0 + g2 + 2.0 * SMOKE_G * mu, 1.5));
    // the room: an isotropic glow, the environment seen blurred from all around
    vec3 room = 0.5 * (environment(vec3(0.0, 1.0, 0.0), 7.0) + environment(-d, 7.0));
    vec3 key = vec3(0.0);
    float step_ = path / float(SMOKE_SAMPLES);
    for (int k = 0; k < SMOKE_SAMPLES; ++k) {
        float s0 = step_ * float(k), s1 = s0 + step_;
        // the light scattered in over [s0, s1], seen through the smoke before s0
        float weight = exp(-sigma * s0) - exp(-sigma * s1);
        vec3 x = u_eye + (ta + 0.5 * (s0 + s1)) * d;
        key += weight * exp(-sigma * exit_distance(x, l)) * vec3(KEY_LIGHT * 4.0 * 3.14159265 * phase);
    }
    vec3 scattered = albedo * (room * (1.0 - transmit) + key);
    return vec4(scattered, 1.0 - transmit);
}
#endif

void main() {
    vec3 d = normalize(v_world - u_eye);
    vec3 oc = u_eye - v_center;
    float b = dot(oc, d);
    float r2 = v_radius * v_radius;
    float miss2 = max(dot(oc, oc) - b * b, 0.0);      // squared distance of the ray from the centre
    float pixel = max(-b, 1e-6) * u_pixel_angle;
    float coverage = clamp((v_radius - sqrt(miss2)) / pixel + 0.5, 0.0, 1.0);
    if (coverage <= 0.0) discard;
    float half_chord = sqrt(max(r2 - miss2, 0.0));
    float t0 = -b - half_chord, t1 = -b + half_chord;
    int hit0 = -1, hit1 = -1;
#ifdef WALLS
    int first = int(v_info.x + 0.5), count = int(v_info.y + 0.5);
    for (int t = first; t < first + count; ++t) {
        vec4 w = wall_plane(t);
#ifdef CURVED
        vec3 c; float rw;
        float kappa = wall_info(t).y;
        if (kappa < 0.0 && wall_sphere(t, v_center, c, rw)) {
            // bulging away: the cell lies inside the wall's sphere
            vec3 oc_w = u_eye - c;
            float bw = dot(oc_w, d);
            float disc = bw * bw - (dot(oc_w, oc_w) - rw * rw);
            if (disc < 0.0) { t0 = 1.0; t1 = 0.0; break; }
            float q = sqrt(disc);
            if (-bw - q > t0) { t0 = -bw - q; hit0 = t; }
            if (-bw + q < t1) { t1 = -bw + q; hit1 = t; }
            continue;
        }
#endif
        float along = dot(w.xyz, d);
        float room = w.w - dot(w.xyz, u_eye);
        // a ray parallel to the wall counts as leaving it far away, or at once when it
        // runs outside (selects, not branches: a SIMD rasteriser runs both sides anyway)
        float tw = room / (abs(along) < 1e-12 ? 1e-12 : along);
        bool exits = along >= 0.0 || abs(along) < 1e-12;
        if (exits && tw < t1) { t1 = tw; hit1 = t; }
        if (!exits && tw > t0) { t0 = tw; hit0 = t; }
    }
#ifdef CURVED
    // walls bulging into the bubble: their lenses are the neighbours'
    for (int t = first; t < first + count && t0 <= t1; ++t) {
        vec3 c; float rw;
        float kappa = wall_info(t).y;
        if (kappa <= 0.0 || !wall_sphere(t, v_center, c, rw)) continue;
        vec3 oc_w = u_eye - c;
        float bw = dot(oc_w, d);
        float disc = bw * bw - (dot(oc_w, oc_w) - rw * rw);
        if (disc <= 0.0) continue;
        float q = sqrt(disc);
        float s0 = -bw - q, s1 = -bw + q;
        if (s0 <= t0 && s1 > t0) { t0 = s1; hit0 = t; }        // starts in the lens
        else if (s0 > t0 && s0 < t1) { t1 = s0; hit1 = t; }    // runs into it
    }
#endif
#endif
    if (t0 > t1 || t1 <= 0.0) discard;
    vec3 x_front, x_back;
    vec4 front = surface(max(t0, 0.0), t0 > 0.0 ? hit0 : -2, true, d, coverage, x_front);
#ifdef ID_PASS
    vec4 clip = u_viewproj * vec4(x_front, 1.0);
    gl_FragDepth = 0.5 + 0.5 * clip.z / clip.w;
    f_color = vec4(x_front, v_id + 1.0);
#else
    // back surface first, the front one over it: with premultiplied alpha one fragment
    // gives exactly what two blended passes would
    vec4 back = surface(t1, hit1, false, d, coverage, x_back);
#ifdef SMOKE
    if (v_info.z > 0.0) {
        // the smoke between the film's front and back, over the back
        vec4 medium = smoke_medium(max(t0, 0.0), t1, d) * coverage;
        back = medium + (1.0 - medium.a) * back;
    }
#endif
    vec4 c = front + (1.0 - front.a) * back;
    if (c.a <= 0.0) discard;
    f_color = c;
#endif
}
