// Ray-cast path: each bubble is a camera-facing quad covering its sphere's silhouette; the
// fragment shader finds the exact surface of the bubble's cell (sphere ∩ wall half-spaces)
// along each pixel's ray. One instanced draw, instances far to near.

uniform mat4 u_viewproj;
uniform vec3 u_eye;
uniform vec3 u_up;

in vec2 in_corner;            // corner of a polygon around the unit circle
in vec3 in_center;            // per instance
in float in_radius;
in vec4 in_info;              // wall first, wall count, smoky, unused
in float in_id;
in float in_film;             // film thickness, nm at the bottom at t = 0 (FILM)

out vec3 v_world;
flat out vec3 v_center;
flat out float v_radius;
flat out vec4 v_info;
flat out float v_id;
flat out float v_film;

void main() {
    vec3 to_centre = in_center - u_eye;
    float dist = length(to_centre);
    vec3 w = to_centre / max(dist, 1e-12);
    vec3 side = cross(w, u_up);
    if (dot(side, side) < 1e-8) side = cross(w, vec3(1.0, 0.0, 0.0));   // straight above or below
    vec3 right = normalize(side);
    vec3 up = cross(right, w);
    // the silhouette of a sphere seen from distance D, at the centre's depth: R D / sqrt(D² - R²)
    float half_size = dist > 1.02 * in_radius
        ? in_radius * dist / sqrt(dist * dist - in_radius * in_radius) * 1.02 : 8.0 * in_radius;
    // with the eye inside the sphere the quad moves in front of the eye and grows
    vec3 at = dist > 1.02 * in_radius ? in_center : u_eye + w * 0.5 * in_radius;
    v_world = at + half_size * (in_corner.x * right + in_corner.y * up);
    v_center = in_center;
    v_radius = in_radius;
    v_info = in_info;
    v_id = in_id;
    v_film = in_film;
    gl_Position = u_viewproj * vec4(v_world, 1.0);
}
