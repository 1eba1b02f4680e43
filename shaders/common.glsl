// Shared by the bubble and sky shaders. Colours are linear RGB; sRGB only at the end.

vec3 srgb_to_linear(vec3 c) {
    return mix(c / 12.92, pow((c + 0.055) / 1.055, vec3(2.4)), step(vec3(0.04045), c));
}

#ifdef ENVIRONMENT
uniform samplerCube u_env;
vec3 environment(vec3 d, float lod) { return srgb_to_linear(textureLod(u_env, d, lod).rgb); }
#else
// no cube map: a plain studio gradient
vec3 environment(vec3 d, float lod) {
    float y = d.y;
    vec3 sky = mix(vec3(0.05, 0.06, 0.09), vec3(0.25, 0.32, 0.45), clamp(y, 0.0, 1.0));
    vec3 floor_ = vec3(0.02);
    return mix(floor_, sky, smoothstep(-0.02, 0.02, y)) + vec3(0.5, 0.35, 0.2) * exp(-y * y / 0.005);
}
#endif
