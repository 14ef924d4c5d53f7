//! The 3D renderer: every wgpu pipeline of the station. It draws keyframe clouds as point
//! splats and meshes (floor and walls, planes, robots, paths, markers) into its own colour and
//! depth target, which the 3D view shows as an egui texture and the benchmark reads back.
//!
//! Each keyframe's points live in one GPU buffer in the keyframe's camera frame, with the
//! keyframe's pose in a small uniform of its own: a SLAM correction rewrites 80 bytes, not the
//! points.

use bytemuck::{Pod, Zeroable};
use glam::{Mat4, Vec3, Vec4};
use std::collections::BTreeMap;
use wgpu::util::DeviceExt;

/// The colour target's format: plain 8-bit RGBA, so colours from JPEG frames and egui's
/// palette pass through unchanged when egui samples the target.
pub const COLOUR_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Rgba8Unorm;
const DEPTH_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Depth32Float;

/// One cloud point as stored on the GPU: 16 bytes.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct PointVertex {
    /// Position in the keyframe's camera frame (m).
    pub position: [f32; 3],
    /// Colour, RGBA.
    pub colour: [u8; 4],
}

/// One mesh vertex: position in the map frame (m) and colour (RGBA, alpha for translucency).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct MeshVertex {
    /// Position (m).
    pub position: [f32; 3],
    /// Colour, RGBA.
    pub colour: [u8; 4],
}

/// How a mesh is drawn.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub enum MeshKind {
    /// Opaque triangles, depth-tested and written.
    Opaque,
    /// Lines, depth-tested.
    Lines,
    /// Translucent triangles, drawn last, depth-tested but not written.
    Translucent,
}

/// What the camera sees, as the shader takes it.
#[repr(C)]
#[derive(Clone, Copy, Debug, Pod, Zeroable)]
pub struct CameraUniform {
    /// Projection × view.
    pub view_proj: [[f32; 4]; 4],
    /// Viewport size (px).
    pub viewport: [f32; 2],
    /// Focal length (px).
    pub focal_px: f32,
    /// Splat radius (m).
    pub point_radius: f32,
    /// Where the camera is (m, map frame).
    pub eye: [f32; 3],
    /// Padding to the shader's 16-byte alignment.
    pub _pad: f32,
}

#[repr(C)]
#[derive(Clone, Copy, Debug, Pod, Zeroable)]
struct ModelUniform {
    model: [[f32; 4]; 4],
    tint: [f32; 4],
}

struct GpuCloud {
    points: wgpu::Buffer,
    count: u32,
    model: wgpu::Buffer,
    bind: wgpu::BindGroup,
    pose: Mat4,
    /// Bounding sphere in the cloud's own frame: centre and radius (m).
    bounds: (Vec3, f32),
    /// Drawn (a review keeps the clouds of keyframes not taken yet at the moment shown, hidden).
    visible: bool,
}

/// A cloud is drawn a pixel per point when its nearest point's splat would be smaller than
/// this (px, radius): six times fewer vertices, and no visible difference.
const PIXEL_POINTS_BELOW: f32 = 1.0;

fn bounding_sphere(points: &[PointVertex]) -> (Vec3, f32) {
    if points.is_empty() {
        return (Vec3::ZERO, 0.0);
    }
    let (mut lo, mut hi) = (Vec3::splat(f32::MAX), Vec3::splat(f32::MIN));
    for p in points {
        let v = Vec3::from_array(p.position);
        lo = lo.min(v);
        hi = hi.max(v);
    }
    let centre = (lo + hi) / 2.0;
    (centre, (hi - centre).length())
}

struct GpuMesh {
    kind: MeshKind,
    buffer: wgpu::Buffer,
    capacity: u64,
    count: u32,
}

struct Target {
    size: [u32; 2],
    colour: wgpu::Texture,
    colour_view: wgpu::TextureView,
    depth_view: wgpu::TextureView,
}

/// The renderer and everything it holds on the GPU.
pub struct SceneRenderer {
    device: wgpu::Device,
    queue: wgpu::Queue,
    point_pipeline: wgpu::RenderPipeline,
    pixel_pipeline: wgpu::RenderPipeline,
    mesh_pipelines: BTreeMap<MeshKind, wgpu::RenderPipeline>,
    camera_buffer: wgpu::Buffer,
    camera_bind: wgpu::BindGroup,
    model_layout: wgpu::BindGroupLayout,
    identity_bind: wgpu::BindGroup,
    clouds: BTreeMap<u64, GpuCloud>,
    meshes: BTreeMap<&'static str, GpuMesh>,
    target: Option<Target>,
    /// The background colour.
    pub clear: wgpu::Color,
    /// Skip clouds outside the view and draw far ones a pixel per point (else every cloud as
    /// splats: the benchmark's baseline).
    pub level_of_detail: bool,
}

/// The six planes of the view frustum of `view_proj` (wgpu's clip space, depth 0 to 1), each
/// (normal, offset) with the normal pointing inside and of unit length.
fn frustum_planes(view_proj: Mat4) -> [Vec4; 6] {
    let r = |i| view_proj.row(i);
    let planes = [
        r(3) + r(0),
        r(3) - r(0),
        r(3) + r(1),
        r(3) - r(1),
        r(2),
        r(3) - r(2),
    ];
    planes.map(|p| p / p.truncate().length().max(1e-12))
}

/// Whether a sphere lies wholly outside the frustum.
fn outside(planes: &[Vec4; 6], centre: Vec3, radius: f32) -> bool {
    planes
        .iter()
        .any(|p| p.truncate().dot(centre) + p.w < -radius)
}

fn uniform_layout(device: &wgpu::Device, label: &str) -> wgpu::BindGroupLayout {
    device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
        label: Some(label),
        entries: &[wgpu::BindGroupLayoutEntry {
            binding: 0,
            visibility: wgpu::ShaderStages::VERTEX,
            ty: wgpu::BindingType::Buffer {
                ty: wgpu::BufferBindingType::Uniform,
                has_dynamic_offset: false,
                min_binding_size: None,
            },
            count: None,
        }],
    })
}

const VERTEX_ATTRIBUTES: [wgpu::VertexAttribute; 2] =
    wgpu::vertex_attr_array![0 => Float32x3, 1 => Unorm8x4];

impl SceneRenderer {
    /// Builds the pipelines on `device`.
    pub fn new(device: &wgpu::Device, queue: &wgpu::Queue) -> Self {
        let shader = device.create_shader_module(wgpu::ShaderModuleDescriptor {
            label: Some("points.wgsl"),
            source: wgpu::ShaderSource::Wgsl(include_str!("../../../shaders/points.wgsl").into()),
        });
        let camera_layout = uniform_layout(device, "camera");
        let model_layout = uniform_layout(device, "model");
        let layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("scene"),
            bind_group_layouts: &[Some(&camera_layout), Some(&model_layout)],
            immediate_size: 0,
        });
        let vertex_layout = |step_mode| wgpu::VertexBufferLayout {
            array_stride: std::mem::size_of::<PointVertex>() as u64,
            step_mode,
            attributes: &VERTEX_ATTRIBUTES,
        };
        let pipeline = |label: &str,
                        entry: &str,
                        step_mode: wgpu::VertexStepMode,
                        topology: wgpu::PrimitiveTopology,
                        blend: bool,
                        depth_write: bool| {
            device.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
                label: Some(label),
                layout: Some(&layout),
                vertex: wgpu::VertexState {
                    module: &shader,
                    entry_point: Some(entry),
                    compilation_options: Default::default(),
                    buffers: &[Some(vertex_layout(step_mode))],
                },
                primitive: wgpu::PrimitiveState {
                    topology,
                    ..Default::default()
                },
                depth_stencil: Some(wgpu::DepthStencilState {
                    format: DEPTH_FORMAT,
                    depth_write_enabled: Some(depth_write),
                    depth_compare: Some(wgpu::CompareFunction::LessEqual),
                    stencil: Default::default(),
                    bias: Default::default(),
                }),
                multisample: Default::default(),
                fragment: Some(wgpu::FragmentState {
                    module: &shader,
                    entry_point: Some("fs_colour"),
                    compilation_options: Default::default(),
                    targets: &[Some(wgpu::ColorTargetState {
                        format: COLOUR_FORMAT,
                        blend: blend.then_some(wgpu::BlendState::ALPHA_BLENDING),
                        write_mask: wgpu::ColorWrites::ALL,
                    })],
                }),
                multiview_mask: None,
                cache: None,
            })
        };
        let point_pipeline = pipeline(
            "points",
            "vs_point",
            wgpu::VertexStepMode::Instance,
            wgpu::PrimitiveTopology::TriangleList,
            false,
            true,
        );
        let pixel_pipeline = pipeline(
            "pixel points",
            "vs_pixel",
            wgpu::VertexStepMode::Vertex,
            wgpu::PrimitiveTopology::PointList,
            false,
            true,
        );
        let mut mesh_pipelines = BTreeMap::new();
        for (kind, topology, blend, write) in [
            (
                MeshKind::Opaque,
                wgpu::PrimitiveTopology::TriangleList,
                false,
                true,
            ),
            (
                MeshKind::Lines,
                wgpu::PrimitiveTopology::LineList,
                false,
                true,
            ),
            (
                MeshKind::Translucent,
                wgpu::PrimitiveTopology::TriangleList,
                true,
                false,
            ),
        ] {
            mesh_pipelines.insert(
                kind,
                pipeline(
                    "mesh",
                    "vs_mesh",
                    wgpu::VertexStepMode::Vertex,
                    topology,
                    blend,
                    write,
                ),
            );
        }
        let camera_buffer = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("camera"),
            size: std::mem::size_of::<CameraUniform>() as u64,
            usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let camera_bind = device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("camera"),
            layout: &camera_layout,
            entries: &[wgpu::BindGroupEntry {
                binding: 0,
                resource: camera_buffer.as_entire_binding(),
            }],
        });
        let (_, identity_bind) = Self::model_binding(device, &model_layout, Mat4::IDENTITY);
        Self {
            device: device.clone(),
            queue: queue.clone(),
            point_pipeline,
            pixel_pipeline,
            mesh_pipelines,
            camera_buffer,
            camera_bind,
            model_layout,
            identity_bind,
            clouds: BTreeMap::new(),
            meshes: BTreeMap::new(),
            target: None,
            clear: wgpu::Color {
                r: 0.11,
                g: 0.12,
                b: 0.14,
                a: 1.0,
            },
            level_of_detail: true,
        }
    }

    fn model_binding(
        device: &wgpu::Device,
        layout: &wgpu::BindGroupLayout,
        model: Mat4,
    ) -> (wgpu::Buffer, wgpu::BindGroup) {
        let uniform = ModelUniform {
            model: model.to_cols_array_2d(),
            tint: Vec4::ONE.to_array(),
        };
        let buffer = device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
            label: Some("model"),
            contents: bytemuck::bytes_of(&uniform),
            usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
        });
        let bind = device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("model"),
            layout,
            entries: &[wgpu::BindGroupEntry {
                binding: 0,
                resource: buffer.as_entire_binding(),
            }],
        });
        (buffer, bind)
    }

    /// Uploads a keyframe's points (in its camera frame) with its pose, replacing any cloud of
    /// that id.
    pub fn set_cloud(&mut self, id: u64, points: &[PointVertex], pose: Mat4) {
        let (model, bind) = Self::model_binding(&self.device, &self.model_layout, pose);
        let buffer = self
            .device
            .create_buffer_init(&wgpu::util::BufferInitDescriptor {
                label: Some("cloud"),
                contents: bytemuck::cast_slice(points),
                usage: wgpu::BufferUsages::VERTEX,
            });
        self.clouds.insert(
            id,
            GpuCloud {
                points: buffer,
                count: points.len() as u32,
                model,
                bind,
                pose,
                bounds: bounding_sphere(points),
                visible: true,
            },
        );
    }

    /// Moves a keyframe's cloud: only its pose is written.
    pub fn set_cloud_pose(&mut self, id: u64, pose: Mat4) {
        if let Some(cloud) = self.clouds.get_mut(&id) {
            cloud.pose = pose;
            let uniform = ModelUniform {
                model: pose.to_cols_array_2d(),
                tint: Vec4::ONE.to_array(),
            };
            self.queue
                .write_buffer(&cloud.model, 0, bytemuck::bytes_of(&uniform));
        }
    }

    /// Shows or hides a cloud.
    pub fn set_cloud_visible(&mut self, id: u64, visible: bool) {
        if let Some(cloud) = self.clouds.get_mut(&id) {
            cloud.visible = visible;
        }
    }

    /// Whether the cloud of that id is shown (false when none is held).
    pub fn cloud_visible(&self, id: u64) -> bool {
        self.clouds.get(&id).is_some_and(|c| c.visible)
    }

    /// Points of the cloud of that id, if one is held.
    pub fn cloud_points(&self, id: u64) -> Option<u32> {
        self.clouds.get(&id).map(|c| c.count)
    }

    /// Whether a cloud of that id is held.
    pub fn has_cloud(&self, id: u64) -> bool {
        self.clouds.contains_key(&id)
    }

    /// Ids of the clouds held.
    pub fn cloud_ids(&self) -> impl Iterator<Item = u64> + '_ {
        self.clouds.keys().copied()
    }

    /// Drops a cloud.
    pub fn remove_cloud(&mut self, id: u64) {
        self.clouds.remove(&id);
    }

    /// Points held on the GPU, over all clouds.
    pub fn point_count(&self) -> u64 {
        self.clouds.values().map(|c| u64::from(c.count)).sum()
    }

    /// Points of the clouds shown.
    pub fn visible_point_count(&self) -> u64 {
        self.clouds
            .values()
            .filter(|c| c.visible)
            .map(|c| u64::from(c.count))
            .sum()
    }

    /// Bytes of point data held on the GPU.
    pub fn point_bytes(&self) -> u64 {
        self.clouds.values().map(|c| c.points.size()).sum()
    }

    /// Sets the mesh called `name` (kept until replaced); its buffer grows when needed and is
    /// rewritten in place otherwise.
    pub fn set_mesh(&mut self, name: &'static str, kind: MeshKind, vertices: &[MeshVertex]) {
        let bytes: &[u8] = bytemuck::cast_slice(vertices);
        let needed = (bytes.len() as u64).max(16);
        match self.meshes.get_mut(name) {
            Some(mesh) if mesh.capacity >= needed => {
                self.queue.write_buffer(&mesh.buffer, 0, bytes);
                mesh.count = vertices.len() as u32;
                mesh.kind = kind;
            }
            _ => {
                let capacity = needed.next_power_of_two();
                let buffer = self.device.create_buffer(&wgpu::BufferDescriptor {
                    label: Some(name),
                    size: capacity,
                    usage: wgpu::BufferUsages::VERTEX | wgpu::BufferUsages::COPY_DST,
                    mapped_at_creation: false,
                });
                self.queue.write_buffer(&buffer, 0, bytes);
                self.meshes.insert(
                    name,
                    GpuMesh {
                        kind,
                        buffer,
                        capacity,
                        count: vertices.len() as u32,
                    },
                );
            }
        }
    }

    fn ensure_target(&mut self, size: [u32; 2]) -> bool {
        let size = [size[0].max(1), size[1].max(1)];
        if self.target.as_ref().is_some_and(|t| t.size == size) {
            return false;
        }
        let extent = wgpu::Extent3d {
            width: size[0],
            height: size[1],
            depth_or_array_layers: 1,
        };
        let texture = |label, format, usage| {
            self.device.create_texture(&wgpu::TextureDescriptor {
                label: Some(label),
                size: extent,
                mip_level_count: 1,
                sample_count: 1,
                dimension: wgpu::TextureDimension::D2,
                format,
                usage,
                view_formats: &[],
            })
        };
        let colour = texture(
            "scene colour",
            COLOUR_FORMAT,
            wgpu::TextureUsages::RENDER_ATTACHMENT
                | wgpu::TextureUsages::TEXTURE_BINDING
                | wgpu::TextureUsages::COPY_SRC,
        );
        let depth = texture(
            "scene depth",
            DEPTH_FORMAT,
            wgpu::TextureUsages::RENDER_ATTACHMENT,
        );
        self.target = Some(Target {
            size,
            colour_view: colour.create_view(&Default::default()),
            depth_view: depth.create_view(&Default::default()),
            colour,
        });
        true
    }

    /// The colour target's view, once [`Self::render`] has made it.
    pub fn target_view(&self) -> Option<&wgpu::TextureView> {
        self.target.as_ref().map(|t| &t.colour_view)
    }

    /// Draws everything held as `camera` sees it into a `size` (px) target, and submits. Returns
    /// whether the target was made anew (a view showing it must register it again).
    pub fn render(&mut self, size: [u32; 2], camera: &CameraUniform) -> bool {
        let new_target = self.ensure_target(size);
        self.draw(camera);
        new_target
    }

    fn draw(&mut self, camera: &CameraUniform) -> wgpu::SubmissionIndex {
        self.queue
            .write_buffer(&self.camera_buffer, 0, bytemuck::bytes_of(camera));
        let target = self.target.as_ref().expect("target made before drawing");
        let mut encoder = self
            .device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                label: Some("scene"),
            });
        {
            let mut pass = encoder.begin_render_pass(&wgpu::RenderPassDescriptor {
                label: Some("scene"),
                color_attachments: &[Some(wgpu::RenderPassColorAttachment {
                    view: &target.colour_view,
                    depth_slice: None,
                    resolve_target: None,
                    ops: wgpu::Operations {
                        load: wgpu::LoadOp::Clear(self.clear),
                        store: wgpu::StoreOp::Store,
                    },
                })],
                depth_stencil_attachment: Some(wgpu::RenderPassDepthStencilAttachment {
                    view: &target.depth_view,
                    depth_ops: Some(wgpu::Operations {
                        load: wgpu::LoadOp::Clear(1.0),
                        store: wgpu::StoreOp::Discard,
                    }),
                    stencil_ops: None,
                }),
                timestamp_writes: None,
                occlusion_query_set: None,
                multiview_mask: None,
            });
            pass.set_bind_group(0, &self.camera_bind, &[]);
            for kind in [MeshKind::Opaque, MeshKind::Lines] {
                self.draw_meshes(&mut pass, kind);
            }
            let eye = Vec3::from_array(camera.eye);
            let planes = frustum_planes(Mat4::from_cols_array_2d(&camera.view_proj));
            let lod = self.level_of_detail;
            let (near, far): (Vec<&GpuCloud>, Vec<&GpuCloud>) = self
                .clouds
                .values()
                .filter(|cloud| cloud.visible)
                .filter(|cloud| {
                    let centre = cloud.pose.transform_point3(cloud.bounds.0);
                    !lod || !outside(&planes, centre, cloud.bounds.1)
                })
                .partition(|cloud| {
                    let centre = cloud.pose.transform_point3(cloud.bounds.0);
                    let nearest = ((centre - eye).length() - cloud.bounds.1).max(1e-3);
                    !lod || camera.point_radius * camera.focal_px / nearest >= PIXEL_POINTS_BELOW
                });
            pass.set_pipeline(&self.point_pipeline);
            for cloud in near {
                pass.set_bind_group(1, &cloud.bind, &[]);
                pass.set_vertex_buffer(0, cloud.points.slice(..));
                pass.draw(0..6, 0..cloud.count);
            }
            pass.set_pipeline(&self.pixel_pipeline);
            for cloud in far {
                pass.set_bind_group(1, &cloud.bind, &[]);
                pass.set_vertex_buffer(0, cloud.points.slice(..));
                pass.draw(0..cloud.count, 0..1);
            }
            self.draw_meshes(&mut pass, MeshKind::Translucent);
        }
        self.queue.submit(std::iter::once(encoder.finish()))
    }

    fn draw_meshes(&self, pass: &mut wgpu::RenderPass<'_>, kind: MeshKind) {
        pass.set_pipeline(&self.mesh_pipelines[&kind]);
        pass.set_bind_group(1, &self.identity_bind, &[]);
        for mesh in self
            .meshes
            .values()
            .filter(|m| m.kind == kind && m.count > 0)
        {
            pass.set_vertex_buffer(0, mesh.buffer.slice(..));
            pass.draw(0..mesh.count, 0..1);
        }
    }

    /// Draws as [`Self::render`] does and waits for the GPU to finish: what a frame costs.
    pub fn render_and_wait(&mut self, size: [u32; 2], camera: &CameraUniform) {
        self.ensure_target(size);
        let index = self.draw(camera);
        let _ = self.device.poll(wgpu::PollType::Wait {
            submission_index: Some(index),
            timeout: None,
        });
    }

    /// Reads the colour target back (RGBA rows, top first).
    pub fn read_target(&self) -> Option<image::RgbaImage> {
        let target = self.target.as_ref()?;
        let [width, height] = target.size;
        let unpadded = width as usize * 4;
        let align = wgpu::COPY_BYTES_PER_ROW_ALIGNMENT as usize;
        let padded = unpadded.div_ceil(align) * align;
        let buffer = self.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("readback"),
            size: (padded * height as usize) as u64,
            usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let mut encoder = self
            .device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                label: Some("readback"),
            });
        encoder.copy_texture_to_buffer(
            target.colour.as_image_copy(),
            wgpu::TexelCopyBufferInfo {
                buffer: &buffer,
                layout: wgpu::TexelCopyBufferLayout {
                    offset: 0,
                    bytes_per_row: Some(padded as u32),
                    rows_per_image: None,
                },
            },
            wgpu::Extent3d {
                width,
                height,
                depth_or_array_layers: 1,
            },
        );
        let index = self.queue.submit(std::iter::once(encoder.finish()));
        let slice = buffer.slice(..);
        let (tx, rx) = std::sync::mpsc::channel();
        slice.map_async(wgpu::MapMode::Read, move |r| drop(tx.send(r)));
        self.device
            .poll(wgpu::PollType::Wait {
                submission_index: Some(index),
                timeout: None,
            })
            .ok()?;
        rx.recv().ok()?.ok()?;
        let data = slice.get_mapped_range().ok()?;
        let pixels: Vec<u8> = data
            .chunks_exact(padded)
            .flat_map(|row| row[..unpadded].iter().copied())
            .collect();
        image::RgbaImage::from_raw(width, height, pixels)
    }
}

/// A wgpu device of its own, for the benchmark and tools that render without a window: the
/// first adapter wgpu offers (software ones included).
pub fn headless_device() -> Result<(wgpu::Adapter, wgpu::Device, wgpu::Queue), String> {
    let instance =
        wgpu::Instance::new(wgpu::InstanceDescriptor::new_without_display_handle_from_env());
    let adapter = pollster::block_on(instance.request_adapter(&wgpu::RequestAdapterOptions {
        power_preference: wgpu::PowerPreference::HighPerformance,
        force_fallback_adapter: false,
        compatible_surface: None,
        apply_limit_buckets: false,
    }))
    .map_err(|e| {
        format!(
            "no GPU adapter ({e}); install a Vulkan or GL driver (Debian: mesa-vulkan-drivers \
             libvulkan1 libegl1 for the software adapters)"
        )
    })?;
    // All the adapter offers: big clouds want its largest buffers.
    let limits = adapter.limits();
    let (device, queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
        label: Some("station"),
        required_limits: limits,
        ..Default::default()
    }))
    .map_err(|e| format!("cannot open the GPU device: {e}"))?;
    Ok((adapter, device, queue))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::render::camera::OrbitCamera;

    #[test]
    fn spheres_out_of_view_are_outside_the_frustum_and_those_in_it_or_across_it_are_not() {
        let camera = OrbitCamera {
            target: Vec3::ZERO,
            distance: 10.0,
            yaw: 0.0,
            pitch: 0.3,
            ..Default::default()
        };
        let planes = frustum_planes(camera.view_proj(16.0 / 9.0));
        assert!(!outside(&planes, Vec3::ZERO, 0.1));
        // Behind the camera, far to the side, beyond the far plane.
        assert!(outside(&planes, camera.eye() * 2.0, 1.0));
        assert!(outside(&planes, Vec3::new(0.0, 40.0, 0.0), 1.0));
        assert!(outside(&planes, Vec3::new(-2000.0, 0.0, 0.0), 10.0));
        // Its centre out of view, but reaching into it.
        assert!(!outside(&planes, Vec3::new(0.0, 40.0, 0.0), 38.0));
    }
}
