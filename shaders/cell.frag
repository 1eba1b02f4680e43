// The exact surface of a bubble's cell along the pixel's ray: enter at the latest of the
// sphere's and the walls' entries, leave at the earliest exit (a convex set). The exit
// point is the back of the film, the entry point its front. The sphere's silhouette is
// anti-aliased analytically (coverage from the ray's distance to the centre, in pixels).
// CURVED: a wall bulging away from the bubble bounds it by its sphere instead of its
// plane (the cell stays convex); one bulging into it also cuts away what lies inside its
// sphere: where the ray would cross that lens and come back into the cell (near the
// rim of the face, seen edge on), the cell ends where the ray enters the lens.

uniform mat4 u_viewproj;
uniform vec3 u_eye;
uniform vec3 u_light_dir;
uniform float u_pixel_angle;      // world size of a pixel at unit distance

in vec3 v_world;
flat in vec3 v_center;
flat in float v_radius;
flat in vec4 v_info;
flat in float v_id;
out vec4 f_color;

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
        if (wall_sphere(wall_plane(hit), kappa, v_center, v_radius, c, rw))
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
    vec4 c = shade(x, normalize(n_out), facing, on_wall, v_info.z > 0.5, u_eye, v_center,
                   v_radius, u_light_dir);
    return c * (on_wall ? 1.0 : coverage);
#endif
}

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
        if (kappa < 0.0 && wall_sphere(w, kappa, v_center, v_radius, c, rw)) {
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
        if (kappa <= 0.0 || !wall_sphere(wall_plane(t), kappa, v_center, v_radius, c, rw)) continue;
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
    vec4 back = v_info.z > 0.5 ? vec4(0.0) : surface(t1, hit1, false, d, coverage, x_back);
    vec4 c = front + (1.0 - front.a) * back;
    if (c.a <= 0.0) discard;
    f_color = c;
#endif
}
