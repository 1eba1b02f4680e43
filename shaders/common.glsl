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

#ifdef FILM
// Thin-film interference (render/film.py): the reflectance of a soap film, linear RGB,
// tabulated over (thickness / FILM_MAX_NM, cos θ) and sampled between texel centres.
uniform sampler2D u_film;
uniform float u_film_drainage;    // s
uniform float u_time;             // s
const float FILM_MAX_NM = 1500.0;
const float FILM_TOP = 0.1;       // keeps the top from starting black (depth offset)

// The film drains under gravity: thinner towards the top, as h ∝ sqrt(depth / t), the
// similarity profile of a vertical film draining between rigid surfaces (Mysels, Shinoda
// & Frankel, "Soap films", 1959), offset at the top by FILM_TOP and at t = 0 by the
// drainage time; and it swirls a little (8%, 4%) as real films do.
float film_thickness(vec3 x, vec3 center, float radius, float thickness0) {
    vec3 q = (x - center) / radius;
    float depth = 0.5 * (1.0 - q.y);                    // 0 at the top, 1 at the bottom
    float swirl = 1.0 + 0.08 * sin(2.5 * q.y + 1.5 * sin(2.0 * q.x + 1.0 + 0.3 * u_time))
                      + 0.04 * sin(4.0 * dot(q, vec3(0.3, 0.5, 0.8)));
    return thickness0 * sqrt((depth + FILM_TOP) / (1.0 + FILM_TOP))
           / sqrt(1.0 + u_time / u_film_drainage) * swirl;
}

vec3 film_reflectance(vec3 x, float cos_i, vec3 center, float radius, float thickness0) {
    vec2 size = vec2(textureSize(u_film, 0));
    vec2 uv = vec2(film_thickness(x, center, radius, thickness0) / FILM_MAX_NM, cos_i);
    return texture(u_film, (clamp(uv, 0.0, 1.0) * (size - 1.0) + 0.5) / size).rgb;
}
#endif

// Premultiplied colour of a point x of a bubble's surface with outward normal n_out.
// front: the surface faces the eye. on_wall: x lies on a shared wall. film0: the
// bubble's film thickness at its bottom at t = 0, nm (FILM).
vec4 shade(vec3 x, vec3 n_out, bool front, bool on_wall, bool smoky, vec3 eye,
           vec3 center, float radius, vec3 light_dir, float film0) {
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
    vec3 h = normalize(normalize(light_dir) + v);
    float spec = pow(max(dot(n, h), 0.0), 1500.0) * 1.5;
#ifdef FILM
    // what the film reflects, by wavelength; it lets the rest through (alpha: its share)
    vec3 reflectance = film_reflectance(x, cos_i, center, radius, film0);
    float alpha = clamp(dot(reflectance, vec3(0.2126, 0.7152, 0.0722)) + 0.02, 0.0, 1.0);
    return vec4(env * reflectance + vec3(spec), alpha);
#else
    float grazing = 1.0 - cos_i;
    float grazing2 = grazing * grazing;
    float fresnel = F0 + (1.0 - F0) * grazing2 * grazing2 * grazing;      // Schlick
    float alpha = clamp(fresnel + 0.02, 0.0, 1.0);
    return vec4(env * fresnel + vec3(spec), alpha);
#endif
}
