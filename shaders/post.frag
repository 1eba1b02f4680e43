// The bubbles were drawn premultiplied over transparent black; put the environment behind
// them here (one full-screen pass, not two), then linear HDR to 8-bit sRGB with a soft
// shoulder so highlights do not clip hard.
uniform sampler2D u_image;
in vec3 v_ray;
out vec4 f_color;

vec3 linear_to_srgb(vec3 c) {
    return mix(12.92 * c, 1.055 * pow(c, vec3(1.0 / 2.4)) - 0.055, step(vec3(0.0031308), c));
}

void main() {
    vec3 d = normalize(v_ray);
    vec4 bubbles = texelFetch(u_image, ivec2(gl_FragCoord.xy), 0);
    vec3 c = bubbles.rgb + (1.0 - bubbles.a) * environment(d, 0.0);
    c = c / (1.0 + c / 8.0);
    f_color = vec4(linear_to_srgb(clamp(c, 0.0, 1.0)), 1.0);
}
