#version 330
// Shading, procedural textures and leaf outlines. Outputs linear radiance, the
// optical-frame depth (metres along the camera's z) and the instance id.
uniform vec3 u_eye;
uniform vec3 u_sun_direction;   // towards the sun
uniform vec3 u_sun_colour;
uniform vec3 u_ambient;
uniform float u_wet;            // 0 dry .. 1 soaked: darker soil, glossier surfaces
uniform int u_lamp;             // night: a lamp beside the camera
uniform vec3 u_lamp_position;
uniform vec3 u_lamp_colour;
uniform vec3 u_lamp_axis;
uniform int u_shadows;
uniform sampler2D u_shadow_map;
uniform mat4 u_light_view_projection;
uniform vec3 u_soil_colour;
uniform vec4 u_soil;            // gravel density, crack amount, residue amount, relief shading
uniform vec2 u_seed;
uniform int u_depth_only;

in vec3 v_world;
in vec3 v_normal;
in vec3 v_albedo;
in vec2 v_leaf_uv;
in float v_depth;
flat in vec4 v_shape;
flat in int v_material;
flat in int v_instance;

layout(location = 0) out vec4 f_colour;
layout(location = 1) out float f_depth;
layout(location = 2) out int f_instance;

const int SOIL = 0, LEAF = 1, STONE = 2, STRAW = 3, BOARD = 4, MARKER = 5;
const float PI = 3.14159265;

uint hash(uvec2 v) {
    v = v * 1664525u + 1013904223u;
    v.x += v.y * 1664525u; v.y += v.x * 1664525u;
    v ^= v >> 16u;
    v.x += v.y * 1664525u; v.y += v.x * 1664525u;
    v ^= v >> 16u;
    return v.x ^ v.y;
}
float random2(vec2 cell) { return float(hash(uvec2(ivec2(cell) + 65536))) / 4294967295.0; }
vec2 random2v(vec2 cell) { return vec2(random2(cell), random2(cell + vec2(17.0, 59.0))); }

float value_noise(vec2 p) {
    vec2 i = floor(p), f = fract(p);
    vec2 w = f * f * (3.0 - 2.0 * f);
    return mix(mix(random2(i), random2(i + vec2(1, 0)), w.x), mix(random2(i + vec2(0, 1)), random2(i + vec2(1, 1)), w.x), w.y);
}
float fbm(vec2 p, int octaves) {
    float sum = 0.0, amplitude = 0.5;
    for (int k = 0; k < octaves; ++k) { sum += amplitude * value_noise(p); p = p * 2.03 + vec2(13.1, 7.7); amplitude *= 0.5; }
    return sum;
}
// Distance to the nearest cell point, to the second nearest, and the nearest cell.
vec3 cellular(vec2 p, out vec2 nearest_cell) {
    vec2 i = floor(p);
    float d1 = 8.0, d2 = 8.0;
    nearest_cell = i;
    for (int y = -1; y <= 1; ++y) for (int x = -1; x <= 1; ++x) {
        vec2 cell = i + vec2(x, y);
        float d = length(cell + random2v(cell) - p);
        if (d < d1) { d2 = d1; d1 = d; nearest_cell = cell; } else if (d < d2) { d2 = d; }
    }
    return vec3(d1, d2, 0.0);
}

vec3 soil_albedo(vec2 p) {
    p += u_seed;
    vec3 colour = u_soil_colour * (0.72 + 0.55 * fbm(p * 45.0, 4)) * (0.85 + 0.3 * fbm(p * 420.0 + 3.0, 2));
    colour *= 0.9 + 0.2 * value_noise(p * 1800.0);  // sub-millimetre grain: what stereo matches at 0.25 m
    vec2 cell;
    vec3 gravel = cellular(p * 140.0, cell);         // pebbles of a few millimetres
    float pebble_radius = 0.12 + 0.25 * random2(cell + 7.0);
    float pebble = step(random2(cell + 5.0), u_soil.x) * (1.0 - smoothstep(pebble_radius - 0.06, pebble_radius, gravel.x));
    vec3 stone_colour = vec3(0.30, 0.28, 0.26) * (0.5 + 0.9 * random2(cell + 11.0));
    colour = mix(colour, stone_colour * (0.8 + 0.4 * value_noise(p * 2500.0)), pebble);
    float patches = u_soil.y * smoothstep(0.45, 0.65, fbm(p * 6.0 + 40.0, 2));  // cracks where the soil dried
    if (patches > 0.01) {
        vec3 plates = cellular(p * 18.0, cell);      // drying cracks between soil plates
        colour *= 1.0 - 0.75 * patches * (1.0 - smoothstep(0.0, 0.02, plates.y - plates.x));
    }
    vec2 q = mat2(0.8, -0.6, 0.6, 0.8) * p;          // crop residue: long thin streaks
    float streak = smoothstep(0.72, 0.76, fbm(vec2(q.x * 30.0, q.y * 160.0), 3)) * u_soil.z;
    colour = mix(colour, vec3(0.55, 0.45, 0.28) * (0.8 + 0.4 * value_noise(p * 900.0)), streak);
    return colour * (1.0 - 0.45 * u_wet);
}

bool shape_inside(vec2 uv, vec4 shape) {
    int kind = int(round(shape.x));
    float u = uv.x, v = abs(uv.y);
    if (kind == 1) {  // grass blade: tapering to a point
        return v <= pow(max(1.0 - u, 0.0), 0.6);
    }
    if (kind == 2) {  // Canada thistle: lanceolate, wavy lobes ending in spines
        float profile = pow(max(sin(PI * pow(u, 0.8)), 0.0), 0.9);
        float phase = fract(u * shape.y);
        float lobe = 1.0 - shape.z * (0.5 - 0.5 * cos(2.0 * PI * phase));
        float to_tip = min(phase, 1.0 - phase);
        float spine = shape.w * 0.45 * profile * max(0.0, 1.0 - to_tip / 0.05);
        return v <= profile * lobe + spine;
    }
    if (kind == 3) {  // shepherd's purse: runcinate, deep lobes, broad terminal lobe
        float profile = 1.7 * pow(max(u, 0.0), 0.55) * pow(max(1.0 - u, 0.0), 0.3);
        float phase = fract(u * shape.y);
        float lobe = u > 0.78 ? 1.0 : 1.0 - shape.z * pow(0.5 - 0.5 * cos(2.0 * PI * phase), 0.6);
        return v <= max(0.1, profile * lobe);
    }
    if (kind == 4) {  // Carolina geranium: round, palmately divided, toothed
        vec2 p = vec2((u - 0.5) * 2.0, uv.y);
        float angle = atan(p.y, p.x);
        float sinus = pow(abs(cos(shape.y * angle / 2.0)), 10.0);
        float radius = (1.0 - shape.z * sinus) * (1.0 - 0.07 * abs(sin(3.0 * shape.y * angle)));
        return length(p) <= radius;
    }
    if (kind == 5) {  // round or oval
        return length(vec2((u - 0.5) * 2.0, uv.y)) <= 1.0;
    }
    return true;
}

float sun_visibility() {
    if (u_shadows == 0) return 1.0;
    vec4 light = u_light_view_projection * vec4(v_world, 1.0);
    vec3 coords = light.xyz / light.w * 0.5 + 0.5;
    if (any(lessThan(coords.xy, vec2(0.0))) || any(greaterThan(coords.xy, vec2(1.0)))) return 1.0;
    // One linear-filtered tap: hard sun shadows with a pixel of soft edge.
    return coords.z - 0.0015 <= texture(u_shadow_map, coords.xy).r ? 1.0 : 0.0;
}

void main() {
    if (v_material == LEAF && !shape_inside(v_leaf_uv, v_shape)) discard;
    f_depth = v_depth;
    f_instance = v_instance + 1;  // 0 is the clear value: nothing drawn
    if (u_depth_only == 1) { f_colour = vec4(0.0); return; }

    vec3 albedo = v_albedo;
    float specular_strength = 0.02, shininess = 20.0;
    if (v_material == SOIL) {
        albedo = soil_albedo(v_world.xy);
        specular_strength = 0.01 + 0.2 * u_wet; shininess = 12.0 + 50.0 * u_wet;
    } else if (v_material == LEAF) {
        int kind = int(round(v_shape.x));
        float midrib = 1.0 - smoothstep(0.03, 0.08, abs(v_leaf_uv.y));
        if (kind == 2) albedo = mix(albedo, vec3(0.55, 0.60, 0.45), 0.55 * midrib);
        else if (kind == 1 || kind == 3) albedo *= 1.0 + 0.3 * midrib;
        if (kind == 1) albedo = mix(albedo, vec3(0.33, 0.10, 0.16), v_shape.w * (1.0 - smoothstep(0.0, 0.18, v_leaf_uv.x)));
        albedo *= 0.9 + 0.2 * value_noise(v_world.xy * 1500.0);
        specular_strength = 0.08 + 0.5 * u_wet; shininess = 30.0 + 50.0 * u_wet;
    } else if (v_material == STONE) {
        albedo *= 0.7 + 0.6 * fbm(v_world.xy * 400.0 + v_world.z * 100.0, 3);
        specular_strength = 0.04 + 0.4 * u_wet; shininess = 25.0;
        albedo *= 1.0 - 0.3 * u_wet;
    } else if (v_material == STRAW) {
        albedo *= 0.75 + 0.5 * value_noise(v_world.xy * 700.0);
    } else if (v_material == BOARD) {
        albedo *= 0.95 + 0.1 * value_noise(v_world.xy * 900.0);
    }

    vec3 n = normalize(v_normal);
    vec3 to_eye = normalize(u_eye - v_world);
    if (dot(n, to_eye) < 0.0) n = -n;  // leaves are two-sided
    vec3 light = u_ambient * albedo;
    float visible = sun_visibility();
    float facing = dot(n, u_sun_direction);
    light += u_sun_colour * visible * (albedo * max(facing, 0.0)
             + (v_material == LEAF ? 0.3 * albedo * max(-facing, 0.0) : vec3(0.0))   // light through the leaf
             + specular_strength * pow(max(dot(n, normalize(u_sun_direction + to_eye)), 0.0), shininess));
    if (u_lamp == 1) {
        vec3 to_lamp = u_lamp_position - v_world;
        float distance = length(to_lamp);
        vec3 l = to_lamp / distance;
        // A lamp beside the lens: inverse-square falloff and a beam that fades off-axis.
        float beam = pow(max(dot(-l, u_lamp_axis), 0.0), 6.0);
        vec3 received = u_lamp_colour * beam / (distance * distance);
        light += received * (albedo * max(dot(n, l), 0.0)
                 + specular_strength * pow(max(dot(n, normalize(l + to_eye)), 0.0), shininess));
    }
    f_colour = vec4(light, 1.0);
}
