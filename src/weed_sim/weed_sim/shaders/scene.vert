#version 330
// World-space geometry into one camera (or, for the shadow pass, the sun).
uniform mat4 u_view;          // world -> eye (OpenGL: looking down -z)
uniform mat4 u_projection;
uniform vec3 u_offset;        // conveyor: the belt and everything on it moves
uniform int u_hidden[8];      // instances removed from this frame (target switching)
uniform int u_hidden_count;

in vec3 in_position;
in vec3 in_normal;
in vec3 in_albedo;
in vec2 in_leaf_uv;
in vec4 in_shape;
in float in_material;
in float in_instance;

out vec3 v_world;
out vec3 v_normal;
out vec3 v_albedo;
out vec2 v_leaf_uv;
out float v_depth;
flat out vec4 v_shape;
flat out int v_material;
flat out int v_instance;

void main() {
    vec3 world = in_position + u_offset;
    int instance = int(round(in_instance));
    bool hidden = false;
    for (int i = 0; i < u_hidden_count; ++i) {
        hidden = hidden || (u_hidden[i] == instance);
    }
    vec4 eye = u_view * vec4(world, 1.0);
    v_world = world;
    v_normal = in_normal;
    v_albedo = in_albedo;
    v_leaf_uv = in_leaf_uv;
    v_depth = -eye.z;
    v_shape = in_shape;
    v_material = int(round(in_material));
    v_instance = instance;
    gl_Position = hidden ? vec4(2.0, 2.0, 2.0, 1.0) : u_projection * eye;
}
