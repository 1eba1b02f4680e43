// Shared by the bubble shaders and the final pass. Colours are linear RGB; sRGB only at the end.

#ifdef ENVIRONMENT
uniform samplerCube u_env;       // an sRGB texture: samples come back linear
vec3 environment(vec3 d, float lod) { return textureLod(u_env, d, lod).rgb; }
#else
// no cube map: a plain studio gradient
vec3 environment(vec3 d, float lod) {
    float y = d.y;
    vec3 sky = mix(vec3(0.05, 0.06, 0.09), vec3(0.25, 0.32, 0.45), clamp(y, 0.0, 1.0));
    vec3 floor_ = vec3(0.02);
    return mix(floor_, sky, smoothstep(-0.02, 0.02, y)) + vec3(0.5, 0.35, 0.2) * exp(-y * y / 0.005);
}
#endif

// --- soap film and smoke, shared by the mesh (bubble.frag) and ray-cast (cell.frag) paths
const float F0 = 0.04;            // normal-incidence reflectance of a soap film
const float FILM_N = 1.33;        // refractive index of soapy water

vec3 film_tint(vec3 x, float cos_i, vec3 center, float radius) {
    // interference of a film whose thickness (~0.25-0.55 µm) drifts over the bubble
    vec3 q = (x - center) / radius;
    float d = 0.38 + 0.12 * sin(2.5 * q.y + 1.5 * sin(2.0 * q.x + 1.0))
                   + 0.04 * sin(4.0 * dot(q, vec3(0.3, 0.5, 0.8)));
    float cos_t = sqrt(1.0 - (1.0 - cos_i * cos_i) / (FILM_N * FILM_N));
    vec3 lambda = vec3(0.65, 0.51, 0.475);             // µm, red green blue
    vec3 phase = 4.0 * 3.14159265 * FILM_N * d * cos_t / lambda;
    return 0.45 + 1.1 * (0.5 - 0.5 * cos(phase));
}

// Premultiplied colour of a point x of a bubble's surface with outward normal n_out.
// front: the surface faces the eye. on_wall: x lies on a shared wall.
vec4 shade(vec3 x, vec3 n_out, bool front, bool on_wall, bool smoky, vec3 eye,
           vec3 center, float radius, vec3 light_dir) {
    vec3 v = normalize(eye - x);
    vec3 n = front ? n_out : -n_out;                  // the side facing the viewer
    float cos_i = clamp(dot(n, v), 0.0, 1.0);
    vec3 r = reflect(-v, n);
#ifdef SMOKE
    // one environment lookup for both kinds of film (a shader pays for both branches)
    vec3 env = environment(smoky ? n_out : r, smoky ? 6.0 : 0.0);
    if (smoky) {
        // smoke scatters light: a soft lit white, with a little of the room around it
        float lambert = 0.5 + 0.5 * dot(n_out, normalize(light_dir));
        vec3 milk = vec3(0.82, 0.83, 0.85) * (0.35 + 0.65 * lambert) + 0.6 * env;
        float alpha = on_wall ? 0.93 : 0.82 + 0.15 * (1.0 - cos_i);
        return vec4(milk * alpha, alpha);
    }
#else
    vec3 env = environment(r, 0.0);
#endif
    float grazing = 1.0 - cos_i;
    float grazing2 = grazing * grazing;
    float fresnel = F0 + (1.0 - F0) * grazing2 * grazing2 * grazing;      // Schlick
    vec3 refl = env * film_tint(x, cos_i, center, radius);
    vec3 h = normalize(normalize(light_dir) + v);
    float spec = pow(max(dot(n, h), 0.0), 1500.0) * 1.5;
    float alpha = clamp(fresnel + 0.02, 0.0, 1.0);
    return vec4(refl * fresnel + vec3(spec), alpha);
}
