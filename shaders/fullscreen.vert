// A full-screen triangle, and each pixel's view ray. The near and far planes map to
// NDC affinely under a perspective projection (w is constant on each), so the ray from
// near to far plane is affine in NDC and interpolates exactly from the corners.
uniform mat4 u_inv_viewproj;
out vec3 v_ray;
void main() {
    vec2 p = vec2(float((gl_VertexID << 1) & 2), float(gl_VertexID & 2)) * 2.0 - 1.0;
    vec4 a = u_inv_viewproj * vec4(p, -1.0, 1.0);
    vec4 b = u_inv_viewproj * vec4(p, 1.0, 1.0);
    v_ray = b.xyz / b.w - a.xyz / a.w;
    gl_Position = vec4(p, 0.0, 1.0);
}
