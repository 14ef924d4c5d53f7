// Keyframe clouds as point splats: each point is a screen-facing square drawn as two triangles
// (six vertices of one instance). Points stay in their keyframe's camera frame on the GPU; the
// keyframe's pose is a uniform of its own, so a SLAM correction moves a cloud without re-uploading
// its points.

struct Camera {
    view_proj: mat4x4<f32>,
    // Viewport size (px), the focal length in pixels, and the splat radius (m).
    viewport: vec2<f32>,
    focal_px: f32,
    point_radius: f32,
    // Where the camera is (m, map frame).
    eye: vec3<f32>,
};

struct Model {
    model: mat4x4<f32>,
    // Multiplies the vertex colour: a robot's tint, or ones.
    tint: vec4<f32>,
};

@group(0) @binding(0) var<uniform> camera: Camera;
@group(1) @binding(0) var<uniform> object: Model;

struct PointIn {
    @location(0) position: vec3<f32>,
    @location(1) colour: vec4<f32>,
};

struct VertexOut {
    @builtin(position) clip: vec4<f32>,
    @location(0) colour: vec4<f32>,
};

@vertex
fn vs_point(point: PointIn, @builtin(vertex_index) corner_index: u32) -> VertexOut {
    var corners = array<vec2<f32>, 6>(
        vec2<f32>(-1.0, -1.0), vec2<f32>(1.0, -1.0), vec2<f32>(1.0, 1.0),
        vec2<f32>(-1.0, -1.0), vec2<f32>(1.0, 1.0), vec2<f32>(-1.0, 1.0),
    );
    let world = object.model * vec4<f32>(point.position, 1.0);
    var clip = camera.view_proj * world;
    // The splat covers the point's radius in the world, and never less than one pixel.
    let radius_px = max(camera.point_radius * camera.focal_px / max(clip.w, 1e-3), 0.75);
    let corner = corners[corner_index];
    clip = vec4<f32>(clip.xy + corner * radius_px * 2.0 / camera.viewport * clip.w, clip.zw);
    var out: VertexOut;
    out.clip = clip;
    out.colour = point.colour * object.tint;
    return out;
}

// A far cloud, whose splats would be a pixel or less: one pixel per point, one vertex each.
@vertex
fn vs_pixel(point: PointIn) -> VertexOut {
    var out: VertexOut;
    out.clip = camera.view_proj * object.model * vec4<f32>(point.position, 1.0);
    out.colour = point.colour * object.tint;
    return out;
}

struct MeshIn {
    @location(0) position: vec3<f32>,
    @location(1) colour: vec4<f32>,
};

@vertex
fn vs_mesh(vertex: MeshIn) -> VertexOut {
    var out: VertexOut;
    out.clip = camera.view_proj * object.model * vec4<f32>(vertex.position, 1.0);
    out.colour = vertex.colour * object.tint;
    return out;
}

@fragment
fn fs_colour(in: VertexOut) -> @location(0) vec4<f32> {
    return in.colour;
}
