//! Headless camera rendering through wgpu.
//!
//! One render pass per frame writes two targets — shaded colour, and exact
//! linear depth with the instance id — which are read back together. The
//! semantic map and the per-instance bounding boxes are derived from the
//! instance map on the CPU, so all labels agree with each other pixel for
//! pixel. Works on any adapter wgpu finds: GL through EGL (Mesa llvmpipe on a
//! machine without a GPU), Vulkan (lavapipe or a GPU), Metal, DX12.

pub mod mesh;

use std::sync::{Arc, Once};

use glam::{Affine3A, Mat4, Vec3, Vec4};
use navigator::geometry::CameraIntrinsics;
use navigator::image::{DepthImage, Image, RgbImage};
use serde::Serialize;
use wgpu::util::DeviceExt;

use crate::world::{InstanceId, SemanticClass, World};
use mesh::{GpuMaterial, MAX_MATERIALS, Vertex};

const NEAR_M: f32 = 0.02;
const FAR_M: f32 = 100.0;

#[derive(Debug, thiserror::Error)]
pub enum RenderError {
    #[error(
        "no usable graphics adapter{detail}. Rendering needs one of: OpenGL ES 3 through EGL \
         (Mesa: `apt-get install libegl1 libegl-mesa0 libgl1-mesa-dri`, software llvmpipe works), \
         Vulkan (`apt-get install libvulkan1 mesa-vulkan-drivers` for lavapipe, or a GPU driver), \
         Metal or DX12. Choose one with WGPU_BACKEND=gl|vulkan|metal|dx12 and WGPU_ADAPTER_NAME=<part of its name>."
    )]
    NoAdapter { detail: String },
    #[error("WGPU_ADAPTER_NAME={wanted:?} matches no adapter; available: {available}")]
    AdapterNotFound { wanted: String, available: String },
    #[error("the graphics device could not be opened on {adapter}: {reason}")]
    Device { adapter: String, reason: String },
    #[error("world uses {count} distinct materials; the renderer supports {MAX_MATERIALS}")]
    TooManyMaterials { count: usize },
    #[error("reading the frame back from the GPU failed: {0}")]
    Readback(String),
    #[error("camera resolution {width}x{height} is not supported (1..={max} per side)")]
    Resolution { width: u32, height: u32, max: u32 },
}

/// An opened graphics device.
pub struct Gpu {
    pub device: wgpu::Device,
    pub queue: wgpu::Queue,
    pub info: wgpu::AdapterInfo,
    max_texture_side: u32,
}

impl std::fmt::Debug for Gpu {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Gpu").field("adapter", &self.adapter_summary()).finish()
    }
}

static ADAPTER_LOGGED: Once = Once::new();

impl Gpu {
    /// Opens an adapter, honouring `WGPU_BACKEND` and `WGPU_ADAPTER_NAME`, and
    /// logs the choice once per process (to stderr).
    pub fn new() -> Result<Arc<Gpu>, RenderError> {
        let instance = wgpu::Instance::new(wgpu::InstanceDescriptor::new_without_display_handle_from_env());
        let adapter = pollster::block_on(Self::pick_adapter(&instance))?;
        let info = adapter.get_info();
        let limits = wgpu::Limits::downlevel_defaults().using_resolution(adapter.limits());
        let (device, queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
            label: Some("sim renderer"),
            required_features: wgpu::Features::empty(),
            required_limits: limits.clone(),
            experimental_features: wgpu::ExperimentalFeatures::default(),
            memory_hints: wgpu::MemoryHints::Performance,
            trace: wgpu::Trace::Off,
        }))
        .map_err(|e| RenderError::Device {
            adapter: info.name.clone(),
            reason: e.to_string(),
        })?;
        let gpu = Gpu {
            device,
            queue,
            info,
            max_texture_side: limits.max_texture_dimension_2d,
        };
        ADAPTER_LOGGED.call_once(|| eprintln!("renderer: {}", gpu.adapter_summary()));
        Ok(Arc::new(gpu))
    }

    async fn pick_adapter(instance: &wgpu::Instance) -> Result<wgpu::Adapter, RenderError> {
        let adapters = instance.enumerate_adapters(wgpu::Backends::all()).await;
        if let Ok(wanted) = std::env::var("WGPU_ADAPTER_NAME") {
            let w = wanted.to_lowercase();
            let names: Vec<String> = adapters
                .iter()
                .map(|a| format!("{} ({:?})", a.get_info().name, a.get_info().backend))
                .collect();
            return adapters
                .into_iter()
                .find(|a| a.get_info().name.to_lowercase().contains(&w))
                .ok_or(RenderError::AdapterNotFound {
                    wanted,
                    available: if names.is_empty() {
                        "none".into()
                    } else {
                        names.join(", ")
                    },
                });
        }
        match instance
            .request_adapter(&wgpu::RequestAdapterOptions {
                power_preference: wgpu::PowerPreference::from_env().unwrap_or_default(),
                force_fallback_adapter: false,
                compatible_surface: None,
                ..Default::default()
            })
            .await
        {
            Ok(a) => Ok(a),
            // Some drivers refuse the default request but still enumerate.
            Err(e) => adapters.into_iter().next().ok_or(RenderError::NoAdapter {
                detail: format!(" ({e})"),
            }),
        }
    }

    pub fn adapter_summary(&self) -> String {
        format!(
            "{} ({:?}, {:?}, driver {} {})",
            self.info.name, self.info.backend, self.info.device_type, self.info.driver, self.info.driver_info
        )
    }
}

/// How the colour image is shaded. Labels and depth are the same either way.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Shading {
    /// The worlds' procedural material textures (what the networks are trained on).
    #[default]
    Textured,
    /// Each material's base colour under the same lighting: several times
    /// cheaper on a CPU rasterizer, for runs in which nothing reads the image.
    Flat,
}

/// Where a camera is and how it images.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CameraView {
    pub intrinsics: CameraIntrinsics,
    /// Optical frame (x right, y down, z forward) in the world.
    pub world_from_camera: Affine3A,
}

/// Bounding box of one visible instance, from the instance map.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct InstanceBox {
    pub instance: InstanceId,
    pub class: SemanticClass,
    /// Inclusive pixel bounds.
    pub x_min: u32,
    pub y_min: u32,
    pub x_max: u32,
    pub y_max: u32,
    pub pixel_count: u32,
    /// Whether the box touches the frame edge (the object may extend beyond it).
    pub truncated: bool,
}

impl InstanceBox {
    /// As a navigator box in continuous pixel coordinates (max exclusive).
    pub fn to_bbox(&self) -> navigator::perception::BoundingBox {
        navigator::perception::BoundingBox {
            x_min: self.x_min as f32,
            y_min: self.y_min as f32,
            x_max: (self.x_max + 1) as f32,
            y_max: (self.y_max + 1) as f32,
        }
    }
}

/// All outputs of one render.
#[derive(Clone, Debug, Default)]
pub struct RenderedFrame {
    pub rgb: RgbImage,
    /// Depth along the optical axis in metres; `0.0` where nothing was hit.
    pub depth: DepthImage,
    pub instance: Image<InstanceId>,
    pub semantic: Image<u8>,
    pub boxes: Vec<InstanceBox>,
}

impl RenderedFrame {
    pub fn semantic_class(&self, u: u32, v: u32) -> Option<SemanticClass> {
        self.semantic.get(u, v).and_then(|c| SemanticClass::from_u8(*c))
    }
}

struct Targets {
    width: u32,
    height: u32,
    color: wgpu::Texture,
    /// Rg32Uint: depth bits and instance id.
    labels: wgpu::Texture,
    zbuffer: wgpu::Texture,
    readback: wgpu::Buffer,
    /// Padded bytes per row of the colour plane and of the label plane.
    padded_row: u32,
    padded_row_labels: u32,
}

#[repr(C)]
#[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
struct FrameUniforms {
    view_proj: [[f32; 4]; 4],
    camera_position: [f32; 4],
    camera_forward: [f32; 4],
    params: [f32; 4],
}

/// Renders one world from any number of camera views.
pub struct Renderer {
    gpu: Arc<Gpu>,
    pipeline: wgpu::RenderPipeline,
    pipeline_flat: wgpu::RenderPipeline,
    bind_group: wgpu::BindGroup,
    frame_buffer: wgpu::Buffer,
    static_vb: wgpu::Buffer,
    static_vertex_count: u32,
    litter_vb: Option<wgpu::Buffer>,
    litter_ranges: Vec<mesh::LitterRange>,
    litter_visible: Vec<bool>,
    targets: Option<Targets>,
    class_table: Vec<SemanticClass>,
    exposure: f32,
    triangle_count: usize,
    box_scratch: Vec<(u32, u32, u32, u32, u32)>,
}

impl std::fmt::Debug for Renderer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Renderer")
            .field("triangles", &self.triangle_count)
            .field("adapter", &self.gpu.info.name)
            .finish()
    }
}

impl Renderer {
    pub fn new(gpu: Arc<Gpu>, world: &World) -> Result<Renderer, RenderError> {
        let mesh = mesh::build_world_mesh(world);
        if mesh.materials.len() > MAX_MATERIALS {
            return Err(RenderError::TooManyMaterials {
                count: mesh.materials.len(),
            });
        }
        let device = &gpu.device;
        let shader = device.create_shader_module(wgpu::ShaderModuleDescriptor {
            label: Some("scene shader"),
            source: wgpu::ShaderSource::Wgsl(include_str!("shader.wgsl").into()),
        });
        let uniform_entry = |binding: u32, visibility: wgpu::ShaderStages| wgpu::BindGroupLayoutEntry {
            binding,
            visibility,
            ty: wgpu::BindingType::Buffer {
                ty: wgpu::BufferBindingType::Uniform,
                has_dynamic_offset: false,
                min_binding_size: None,
            },
            count: None,
        };
        let bgl = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("scene bind group layout"),
            entries: &[
                uniform_entry(0, wgpu::ShaderStages::VERTEX_FRAGMENT),
                uniform_entry(1, wgpu::ShaderStages::VERTEX),
            ],
        });
        let layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("scene pipeline layout"),
            bind_group_layouts: &[Some(&bgl)],
            immediate_size: 0,
        });
        let attributes =
            wgpu::vertex_attr_array![0 => Float32x3, 1 => Float32x3, 2 => Float32x2, 3 => Uint32, 4 => Uint32];
        let make_pipeline = |label: &str, fragment_entry: &str| {
            device.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
                label: Some(label),
                layout: Some(&layout),
                vertex: wgpu::VertexState {
                    module: &shader,
                    entry_point: Some("vs_main"),
                    compilation_options: Default::default(),
                    buffers: &[Some(wgpu::VertexBufferLayout {
                        array_stride: std::mem::size_of::<Vertex>() as u64,
                        step_mode: wgpu::VertexStepMode::Vertex,
                        attributes: &attributes,
                    })],
                },
                primitive: wgpu::PrimitiveState {
                    topology: wgpu::PrimitiveTopology::TriangleList,
                    front_face: wgpu::FrontFace::Ccw,
                    cull_mode: Some(wgpu::Face::Back),
                    ..Default::default()
                },
                depth_stencil: Some(wgpu::DepthStencilState {
                    format: wgpu::TextureFormat::Depth32Float,
                    depth_write_enabled: Some(true),
                    depth_compare: Some(wgpu::CompareFunction::Less),
                    stencil: wgpu::StencilState::default(),
                    bias: wgpu::DepthBiasState::default(),
                }),
                multisample: wgpu::MultisampleState::default(),
                fragment: Some(wgpu::FragmentState {
                    module: &shader,
                    entry_point: Some(fragment_entry),
                    compilation_options: Default::default(),
                    targets: &[
                        Some(wgpu::TextureFormat::Rgba8Unorm.into()),
                        Some(wgpu::TextureFormat::Rg32Uint.into()),
                    ],
                }),
                multiview_mask: None,
                cache: None,
            })
        };
        let pipeline = make_pipeline("textured scene pipeline", "fs_main");
        let pipeline_flat = make_pipeline("flat scene pipeline", "fs_flat");
        let frame_buffer = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("frame uniforms"),
            size: std::mem::size_of::<FrameUniforms>() as u64,
            usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let mut materials = mesh.materials.clone();
        materials.resize(
            MAX_MATERIALS,
            GpuMaterial {
                color: [0.0; 4],
                color2: [0.0; 4],
            },
        );
        let material_buffer = device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
            label: Some("materials"),
            contents: bytemuck::cast_slice(&materials),
            usage: wgpu::BufferUsages::UNIFORM,
        });
        let bind_group = device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("scene bind group"),
            layout: &bgl,
            entries: &[
                wgpu::BindGroupEntry {
                    binding: 0,
                    resource: frame_buffer.as_entire_binding(),
                },
                wgpu::BindGroupEntry {
                    binding: 1,
                    resource: material_buffer.as_entire_binding(),
                },
            ],
        });
        let static_vb = device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
            label: Some("static vertices"),
            contents: bytemuck::cast_slice(&mesh.static_vertices),
            usage: wgpu::BufferUsages::VERTEX,
        });
        let litter_vb = (!mesh.litter_vertices.is_empty()).then(|| {
            device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
                label: Some("litter vertices"),
                contents: bytemuck::cast_slice(&mesh.litter_vertices),
                usage: wgpu::BufferUsages::VERTEX,
            })
        });
        Ok(Renderer {
            static_vertex_count: mesh.static_vertices.len() as u32,
            litter_visible: vec![true; mesh.litter_ranges.len()],
            litter_ranges: mesh.litter_ranges,
            triangle_count: mesh.static_vertices.len() / 3 + mesh.litter_vertices.len() / 3,
            gpu,
            pipeline,
            pipeline_flat,
            bind_group,
            frame_buffer,
            static_vb,
            litter_vb,
            targets: None,
            class_table: world.class_table(),
            exposure: 1.0,
            box_scratch: Vec::new(),
        })
    }

    pub fn gpu(&self) -> &Arc<Gpu> {
        &self.gpu
    }

    pub fn triangle_count(&self) -> usize {
        self.triangle_count
    }

    /// Camera exposure/gain applied before the colour is clamped (1 = nominal).
    pub fn set_exposure(&mut self, exposure: f32) {
        self.exposure = exposure.max(0.0);
    }

    /// Hides or shows a litter item (collected litter disappears).
    pub fn set_litter_visible(&mut self, instance: InstanceId, visible: bool) {
        if let Some(i) = self.litter_ranges.iter().position(|r| r.instance == instance) {
            self.litter_visible[i] = visible;
        }
    }

    fn ensure_targets(&mut self, width: u32, height: u32) -> Result<(), RenderError> {
        if width == 0 || height == 0 || width > self.gpu.max_texture_side || height > self.gpu.max_texture_side {
            return Err(RenderError::Resolution {
                width,
                height,
                max: self.gpu.max_texture_side,
            });
        }
        if self
            .targets
            .as_ref()
            .is_some_and(|t| t.width == width && t.height == height)
        {
            return Ok(());
        }
        let device = &self.gpu.device;
        let size = wgpu::Extent3d {
            width,
            height,
            depth_or_array_layers: 1,
        };
        let tex = |label: &str, format: wgpu::TextureFormat, usage: wgpu::TextureUsages| {
            device.create_texture(&wgpu::TextureDescriptor {
                label: Some(label),
                size,
                mip_level_count: 1,
                sample_count: 1,
                dimension: wgpu::TextureDimension::D2,
                format,
                usage,
                view_formats: &[],
            })
        };
        let rt = wgpu::TextureUsages::RENDER_ATTACHMENT | wgpu::TextureUsages::COPY_SRC;
        let align = wgpu::COPY_BYTES_PER_ROW_ALIGNMENT;
        let padded_row = (width * 4).div_ceil(align) * align;
        let padded_row_labels = (width * 8).div_ceil(align) * align;
        let plane = u64::from(padded_row) * u64::from(height);
        let label_plane = u64::from(padded_row_labels) * u64::from(height);
        self.targets = Some(Targets {
            width,
            height,
            color: tex("color", wgpu::TextureFormat::Rgba8Unorm, rt),
            labels: tex("depth and instance", wgpu::TextureFormat::Rg32Uint, rt),
            zbuffer: tex(
                "z buffer",
                wgpu::TextureFormat::Depth32Float,
                wgpu::TextureUsages::RENDER_ATTACHMENT,
            ),
            readback: device.create_buffer(&wgpu::BufferDescriptor {
                label: Some("readback"),
                size: plane + label_plane,
                usage: wgpu::BufferUsages::COPY_DST | wgpu::BufferUsages::MAP_READ,
                mapped_at_creation: false,
            }),
            padded_row,
            padded_row_labels,
        });
        Ok(())
    }

    /// Renders one view into `out` with textured colour, reusing its buffers.
    pub fn render_into(&mut self, view: &CameraView, out: &mut RenderedFrame) -> Result<(), RenderError> {
        self.render_shaded_into(view, Shading::Textured, out)
    }

    /// Renders one view into `out`, reusing its buffers. Depth, instance and
    /// semantic maps and boxes do not depend on `shading`.
    pub fn render_shaded_into(
        &mut self,
        view: &CameraView,
        shading: Shading,
        out: &mut RenderedFrame,
    ) -> Result<(), RenderError> {
        let k = view.intrinsics;
        self.ensure_targets(k.width_px, k.height_px)?;
        let camera_from_world = view.world_from_camera.inverse();
        let proj = projection(&k);
        let view_proj = proj * Mat4::from(camera_from_world);
        let forward = view.world_from_camera.transform_vector3(Vec3::Z).normalize();
        let eye = Vec3::from(view.world_from_camera.translation);
        let uniforms = FrameUniforms {
            view_proj: view_proj.to_cols_array_2d(),
            camera_position: [eye.x, eye.y, eye.z, 1.0],
            camera_forward: [forward.x, forward.y, forward.z, 0.0],
            params: [self.exposure, 0.0, 0.0, 0.0],
        };
        let gpu = Arc::clone(&self.gpu);
        gpu.queue
            .write_buffer(&self.frame_buffer, 0, bytemuck::bytes_of(&uniforms));
        let Some(t) = self.targets.as_ref() else {
            return Err(RenderError::Readback("render targets missing".into()));
        };
        let mut encoder = gpu
            .device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some("frame") });
        {
            let cv = t.color.create_view(&Default::default());
            let lv = t.labels.create_view(&Default::default());
            let zv = t.zbuffer.create_view(&Default::default());
            fn attach(view: &wgpu::TextureView, clear: wgpu::Color) -> Option<wgpu::RenderPassColorAttachment<'_>> {
                Some(wgpu::RenderPassColorAttachment {
                    view,
                    depth_slice: None,
                    resolve_target: None,
                    ops: wgpu::Operations {
                        load: wgpu::LoadOp::Clear(clear),
                        store: wgpu::StoreOp::Store,
                    },
                })
            }
            let color_attachments = [attach(&cv, wgpu::Color::BLACK), attach(&lv, wgpu::Color::TRANSPARENT)];
            let mut pass = encoder.begin_render_pass(&wgpu::RenderPassDescriptor {
                label: Some("scene"),
                color_attachments: &color_attachments,
                depth_stencil_attachment: Some(wgpu::RenderPassDepthStencilAttachment {
                    view: &zv,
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
            pass.set_pipeline(match shading {
                Shading::Textured => &self.pipeline,
                Shading::Flat => &self.pipeline_flat,
            });
            pass.set_bind_group(0, &self.bind_group, &[]);
            pass.set_vertex_buffer(0, self.static_vb.slice(..));
            pass.draw(0..self.static_vertex_count, 0..1);
            if let Some(vb) = &self.litter_vb {
                pass.set_vertex_buffer(0, vb.slice(..));
                // Merge consecutive visible items into single draws.
                let mut run: Option<(u32, u32)> = None;
                for (r, vis) in self.litter_ranges.iter().zip(&self.litter_visible) {
                    match (run, *vis) {
                        (Some((s, e)), true) if e == r.first_vertex => run = Some((s, r.first_vertex + r.vertex_count)),
                        (_, true) => {
                            if let Some((s, e)) = run {
                                pass.draw(s..e, 0..1);
                            }
                            run = Some((r.first_vertex, r.first_vertex + r.vertex_count));
                        }
                        (_, false) => {}
                    }
                }
                if let Some((s, e)) = run {
                    pass.draw(s..e, 0..1);
                }
            }
        }
        let plane = u64::from(t.padded_row) * u64::from(t.height);
        for (tex, offset, row) in [(&t.color, 0, t.padded_row), (&t.labels, plane, t.padded_row_labels)] {
            encoder.copy_texture_to_buffer(
                wgpu::TexelCopyTextureInfo {
                    texture: tex,
                    mip_level: 0,
                    origin: wgpu::Origin3d::ZERO,
                    aspect: wgpu::TextureAspect::All,
                },
                wgpu::TexelCopyBufferInfo {
                    buffer: &t.readback,
                    layout: wgpu::TexelCopyBufferLayout {
                        offset,
                        bytes_per_row: Some(row),
                        rows_per_image: Some(t.height),
                    },
                },
                wgpu::Extent3d {
                    width: t.width,
                    height: t.height,
                    depth_or_array_layers: 1,
                },
            );
        }
        gpu.queue.submit(Some(encoder.finish()));
        let slice = t.readback.slice(..);
        let (tx, rx) = std::sync::mpsc::channel();
        slice.map_async(wgpu::MapMode::Read, move |r| {
            let _ = tx.send(r);
        });
        gpu.device
            .poll(wgpu::PollType::wait_indefinitely())
            .map_err(|e| RenderError::Readback(e.to_string()))?;
        rx.recv()
            .map_err(|e| RenderError::Readback(e.to_string()))?
            .map_err(|e| RenderError::Readback(e.to_string()))?;
        {
            let data = slice
                .get_mapped_range()
                .map_err(|e| RenderError::Readback(e.to_string()))?;
            let (w, h) = (t.width, t.height);
            let row = t.padded_row as usize;
            // Every pixel of every map is written below.
            out.rgb.resize_for_overwrite(w, h, [0, 0, 0]);
            out.depth.resize_for_overwrite(w, h, 0.0);
            out.instance.resize_for_overwrite(w, h, 0);
            out.semantic.resize_for_overwrite(w, h, 0);
            let plane = plane as usize;
            let lrow = t.padded_row_labels as usize;
            let wu = w as usize;
            let rgb_rows = out.rgb.pixels_mut().chunks_exact_mut(wu);
            let depth_rows = out.depth.pixels_mut().chunks_exact_mut(wu);
            let id_rows = out.instance.pixels_mut().chunks_exact_mut(wu);
            for (y, ((rgb, depth), ids)) in rgb_rows.zip(depth_rows).zip(id_rows).enumerate() {
                let src = &data[y * row..y * row + 4 * wu];
                for (d, s) in rgb.iter_mut().zip(src.chunks_exact(4)) {
                    *d = [s[0], s[1], s[2]];
                }
                let src = &data[plane + y * lrow..plane + y * lrow + 8 * wu];
                for ((d, id), s) in depth.iter_mut().zip(ids.iter_mut()).zip(src.chunks_exact(8)) {
                    let z = f32::from_bits(u32::from_le_bytes([s[0], s[1], s[2], s[3]]));
                    *d = if z.is_finite() && z > 0.0 { z } else { 0.0 };
                    *id = u32::from_le_bytes([s[4], s[5], s[6], s[7]]);
                }
            }
        }
        t.readback.unmap();
        self.derive_labels(out);
        Ok(())
    }

    /// Renders one view into a fresh frame.
    pub fn render(&mut self, view: &CameraView) -> Result<RenderedFrame, RenderError> {
        let mut out = RenderedFrame::default();
        self.render_into(view, &mut out)?;
        Ok(out)
    }

    /// Semantic map and boxes from the instance map.
    fn derive_labels(&mut self, out: &mut RenderedFrame) {
        let (w, h) = out.instance.dimensions();
        let n = self.class_table.len();
        self.box_scratch.clear();
        self.box_scratch.resize(n, (u32::MAX, u32::MAX, 0, 0, 0));
        let ids = out.instance.pixels();
        let sem = out.semantic.pixels_mut();
        for y in 0..h {
            let base = (y * w) as usize;
            let row = &ids[base..base + w as usize];
            // Walk runs of equal ids: one table lookup and box update per run.
            let mut x0 = 0usize;
            while x0 < row.len() {
                let id = row[x0];
                let mut x1 = x0 + 1;
                while x1 < row.len() && row[x1] == id {
                    x1 += 1;
                }
                let id = id as usize;
                let class = self.class_table.get(id).copied().unwrap_or(SemanticClass::Void);
                sem[base + x0..base + x1].fill(class as u8);
                if id != 0 && id < n {
                    let b = &mut self.box_scratch[id];
                    b.0 = b.0.min(x0 as u32);
                    b.1 = b.1.min(y);
                    b.2 = b.2.max(x1 as u32 - 1);
                    b.3 = b.3.max(y);
                    b.4 += (x1 - x0) as u32;
                }
                x0 = x1;
            }
        }
        out.boxes.clear();
        for (id, b) in self.box_scratch.iter().enumerate() {
            if b.4 == 0 {
                continue;
            }
            out.boxes.push(InstanceBox {
                instance: id as InstanceId,
                class: self.class_table[id],
                x_min: b.0,
                y_min: b.1,
                x_max: b.2,
                y_max: b.3,
                pixel_count: b.4,
                truncated: b.0 == 0 || b.1 == 0 || b.2 + 1 == w || b.3 + 1 == h,
            });
        }
    }
}

/// Clip-space projection for the optical frame (x right, y down, z forward)
/// from pinhole intrinsics, so that NDC matches pixel coordinates exactly.
pub fn projection(k: &CameraIntrinsics) -> Mat4 {
    let (w, h) = (k.width_px as f32, k.height_px as f32);
    let a = FAR_M / (FAR_M - NEAR_M);
    Mat4::from_cols(
        Vec4::new(2.0 * k.fx_px / w, 0.0, 0.0, 0.0),
        Vec4::new(0.0, -2.0 * k.fy_px / h, 0.0, 0.0),
        Vec4::new(2.0 * k.cx_px / w - 1.0, 1.0 - 2.0 * k.cy_px / h, a, 1.0),
        Vec4::new(0.0, 0.0, -a * NEAR_M, 0.0),
    )
}
