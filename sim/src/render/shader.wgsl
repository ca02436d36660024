// One pass, two targets (textured by `fs_main`, untextured by `fs_flat`): shaded colour, and an Rg32Uint holding exact linear
// depth (as f32 bits, since R32Float is not renderable on GL) and the instance id.

// Lighting is Lambert from the world's point lights and ambient level, baked
// per vertex at load time (lights and geometry are static) and interpolated.
struct FrameUniforms {
    view_proj: mat4x4<f32>,
    camera_position: vec4<f32>,
    // Unit optical axis in the world frame.
    camera_forward: vec4<f32>,
    // x: exposure
    params: vec4<f32>,
}

struct Material {
    // rgb + texture scale (m)
    color: vec4<f32>,
    // rgb + texture code
    color2: vec4<f32>,
}

@group(0) @binding(0) var<uniform> frame: FrameUniforms;
@group(0) @binding(1) var<uniform> materials: array<Material, 512>;


struct VsIn {
    @location(0) position: vec3<f32>,
    @location(1) irradiance: vec3<f32>,
    @location(2) uv: vec2<f32>,
    @location(3) material: u32,
    @location(4) instance: u32,
}

struct VsOut {
    @builtin(position) clip: vec4<f32>,
    @location(0) world: vec3<f32>,
    @location(1) irradiance: vec3<f32>,
    @location(2) uv: vec2<f32>,
    // The material travels as flat varyings: the vertex stage reads the table,
    // which is far cheaper than a per-pixel lookup on a CPU rasterizer.
    @location(3) @interpolate(flat) color1: vec4<f32>,
    @location(4) @interpolate(flat) color2: vec4<f32>,
    @location(5) @interpolate(flat) instance: u32,
}

struct FsOut {
    @location(0) color: vec4<f32>,
    // x: depth bits, y: instance id
    @location(1) labels: vec2<u32>,
}

@vertex
fn vs_main(v: VsIn) -> VsOut {
    var o: VsOut;
    o.clip = frame.view_proj * vec4<f32>(v.position, 1.0);
    o.world = v.position;
    o.irradiance = v.irradiance;
    o.uv = v.uv;
    let m = materials[v.material];
    o.color1 = m.color;
    o.color2 = m.color2;
    o.instance = v.instance;
    return o;
}

fn hash2(p: vec2<i32>) -> f32 {
    var h: u32 = u32(p.x) * 374761393u + u32(p.y) * 668265263u;
    h = (h ^ (h >> 13u)) * 1274126177u;
    h = h ^ (h >> 16u);
    return f32(h & 0x00ffffffu) / 16777216.0;
}

fn vnoise(p: vec2<f32>) -> f32 {
    let i = vec2<i32>(floor(p));
    let f = fract(p);
    let u = f * f * (3.0 - 2.0 * f);
    let a = hash2(i);
    let b = hash2(i + vec2<i32>(1, 0));
    let c = hash2(i + vec2<i32>(0, 1));
    let d = hash2(i + vec2<i32>(1, 1));
    return mix(mix(a, b, u.x), mix(c, d, u.x), u.y);
}


// Procedural albedo. To stay cheap on CPU rasterizers (which may evaluate
// several branches per pixel block), every kind shares one value-noise sample
// `n` and one cell hash `h`; the cases themselves are plain arithmetic.
fn albedo(m: Material, uv: vec2<f32>, world: vec3<f32>, instance: u32) -> vec3<f32> {
    let c1 = m.color.rgb;
    let c2 = m.color2.rgb;
    let scale = max(m.color.w, 1e-3);
    let kind = u32(m.color2.w + 0.5);
    if (kind == 0u) {
        return c1;
    }
    let t = uv / scale;
    let cell = floor(t);
    let f = fract(t);
    let h = hash2(vec2<i32>(cell));
    // Painted walls and tiles cover most pixels: keep them free of value noise.
    if (kind == 1u) {
        let wave = sin(uv.x * 2.1 + 1.3 * sin(uv.y * 1.7)) * sin(uv.y * 2.9 + 0.7 * uv.x);
        return c1 * (0.96 + 0.04 * wave + 0.02 * h);
    }
    if (kind == 2u) {
        let gw = 0.004 / scale;
        if (min(f.x, f.y) < gw || max(f.x, f.y) > 1.0 - gw) {
            return c2;
        }
        return c1 * (0.9 + 0.16 * h);
    }
    var q = t * 3.0;
    if (kind == 3u) {
        q = vec2<f32>(uv.x * 2.5 + h * 5.0, t.y * 30.0);
    } else if (kind == 4u) {
        q = uv * 250.0;
    } else if (kind == 15u) {
        q = vec2<f32>(uv.x * 3.0, uv.y * 300.0);
    } else if (kind == 12u) {
        q = uv * 150.0;
    } else if (kind == 14u) {
        q = world.xy * 40.0 + vec2<f32>(world.z * 37.0, 0.0);
    }
    let n = vnoise(q);
    switch kind {
        case 1u: { // paint: faint mottling
            return c1 * (0.95 + 0.1 * n);
        }
        case 2u: { // tiles with grout lines
            let gw = 0.004 / scale;
            if (min(f.x, f.y) < gw || max(f.x, f.y) > 1.0 - gw) {
                return c2;
            }
            return c1 * (0.9 + 0.16 * h);
        }
        case 3u: { // wood planks along u, staggered board ends, grain
            let board_end = fract(uv.x / 1.2 + h) < 0.004;
            if (f.y < 0.03 || board_end) {
                return c2 * 0.8;
            }
            return mix(c1, c2, n * 0.8) * (0.9 + 0.2 * h);
        }
        case 4u: { // carpet fibres
            return mix(c1, c2, n);
        }
        case 5u: { // concrete: mottled with dark specks
            return mix(c1 * (0.88 + 0.24 * n), c2, step(0.9, h * n + 0.2 * n));
        }
        case 6u: { // picture: soft colour fields
            let third = vec3<f32>(c1.g, c2.b, c1.r);
            return mix(mix(c1, c2, smoothstep(0.35, 0.65, n)), third, step(0.75, h));
        }
        case 7u: { // sign: lines of blocky text
            let g = uv * vec2<f32>(40.0, 28.0);
            let row = i32(floor(g.y));
            let word = hash2(vec2<i32>(i32(floor(g.x * 0.25)), row / 4));
            let glyph = hash2(vec2<i32>(floor(g)));
            if (((row & 3) == 1 || (row & 3) == 2) && word > 0.3 && glyph > 0.25) {
                return c2;
            }
            return c1;
        }
        case 8u: { // clock face; uv centred on the axis, scale = radius
            let p = uv / scale;
            let r = length(p);
            if (r > 0.94) {
                return c2;
            }
            // Twelve hour ticks: angle folded into one 30-degree sector.
            let a = atan2(p.y, p.x) / 0.5235988;
            if (r > 0.78 && r < 0.9 && abs(fract(a + 0.5) - 0.5) < 0.06) {
                return c2;
            }
            let hp = dot(p, vec2<f32>(0.4536, 0.8912));
            let hd = abs(dot(p, vec2<f32>(-0.8912, 0.4536)));
            let mp = dot(p, vec2<f32>(0.8253, -0.5646));
            let md = abs(dot(p, vec2<f32>(0.5646, 0.8253)));
            if ((hp > -0.05 && hp < 0.5 && hd < 0.045) || (mp > -0.05 && mp < 0.75 && md < 0.025) || r < 0.05) {
                return c2;
            }
            return c1;
        }
        case 9u: { // glass: gradient with a faint streak
            return mix(c1, c2, 0.6 * fract(world.z * 0.5) + 0.4 * n * n);
        }
        case 10u: { // cardboard with a tape band
            if (abs(f.x - 0.5) < 0.05) {
                return c2;
            }
            return c1 * (0.9 + 0.15 * n);
        }
        case 11u: { // paper with creases
            return c1 * (0.9 + 0.1 * n) - vec3<f32>(0.12 * step(0.93, n));
        }
        case 12u: { // wrapper: printed stripes with sheen
            return mix(c1, c2, step(0.5, fract((uv.x + 0.7 * uv.y) / scale))) * (0.85 + 0.3 * n);
        }
        case 13u: { // peel with brown speckles
            return mix(c1 * (0.92 + 0.08 * h), c2, step(0.8, n));
        }
        case 14u: { // foliage
            return mix(c1, c2, n);
        }
        case 15u: { // brushed metal
            return c1 * (0.88 + 0.12 * n) + c2 * 0.05;
        }
        default: {
            return c1;
        }
    }
}

// Lighting, exposure and display encoding of an albedo, and the label target.
fn shade(in: VsOut, base: vec3<f32>) -> FsOut {
    let linear = base * in.irradiance * frame.params.x;
    // Display encoding with gamma 2.
    let encoded = sqrt(clamp(linear, vec3<f32>(0.0), vec3<f32>(1.0)));
    var o: FsOut;
    o.color = vec4<f32>(encoded, 1.0);
    o.labels = vec2<u32>(bitcast<u32>(dot(in.world - frame.camera_position.xyz, frame.camera_forward.xyz)), in.instance);
    return o;
}

@fragment
fn fs_main(in: VsOut) -> FsOut {
    var m: Material;
    m.color = in.color1;
    m.color2 = in.color2;
    return shade(in, albedo(m, in.uv, in.world, in.instance));
}

// Untextured colour: each material's base colour under the same lighting, and
// the same labels. For runs in which nothing reads the camera image (oracle
// perception), where the procedural textures would cost most of the frame on
// a CPU rasterizer.
@fragment
fn fs_flat(in: VsOut) -> FsOut {
    return shade(in, in.color1.rgb);
}
