uniform mat4 u_inv_viewproj;
in vec2 v_ndc;
out vec4 f_color;
void main() {
    vec4 a = u_inv_viewproj * vec4(v_ndc, -1.0, 1.0);
    vec4 b = u_inv_viewproj * vec4(v_ndc, 1.0, 1.0);
    vec3 d = normalize(b.xyz / b.w - a.xyz / a.w);
    f_color = vec4(environment(d, 0.0), 1.0);
}
