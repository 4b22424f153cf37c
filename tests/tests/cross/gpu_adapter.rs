//! The software adapter exists, is a CPU device, and runs a compute shader.

use wgpu::util::DeviceExt;

#[test]
fn software_adapter_runs_compute() {
    let Some(gpu) = btf_tests::software_gpu() else {
        return;
    };
    assert!(gpu.is_software(), "expected a CPU adapter, got {}", gpu.describe());
    println!("adapter: {}", gpu.describe());

    let n = 256u32;
    let input: Vec<u32> = (0..n).collect();
    let src = "@group(0) @binding(0) var<storage, read_write> data: array<u32>;\n\
               @compute @workgroup_size(64) fn main(@builtin(global_invocation_id) id: vec3<u32>) {\n\
                 data[id.x] = data[id.x] * 3u + 1u;\n}";
    let d = &gpu.device;
    let module = d.create_shader_module(wgpu::ShaderModuleDescriptor {
        label: Some("btf.test.smoke"),
        source: wgpu::ShaderSource::Wgsl(src.into()),
    });
    let buf = d.create_buffer_init(&wgpu::util::BufferInitDescriptor {
        label: Some("btf.test.data"),
        contents: bytemuck::cast_slice(&input),
        usage: wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_SRC,
    });
    let read = d.create_buffer(&wgpu::BufferDescriptor {
        label: Some("btf.test.read"),
        size: (n * 4) as u64,
        usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
        mapped_at_creation: false,
    });
    let pipeline = d.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
        label: Some("btf.test.smoke"),
        layout: None,
        module: &module,
        entry_point: Some("main"),
        compilation_options: Default::default(),
        cache: None,
    });
    let bind = d.create_bind_group(&wgpu::BindGroupDescriptor {
        label: Some("btf.test.bind"),
        layout: &pipeline.get_bind_group_layout(0),
        entries: &[wgpu::BindGroupEntry { binding: 0, resource: buf.as_entire_binding() }],
    });
    let mut enc = d.create_command_encoder(&Default::default());
    {
        let mut pass = enc.begin_compute_pass(&Default::default());
        pass.set_pipeline(&pipeline);
        pass.set_bind_group(0, &bind, &[]);
        pass.dispatch_workgroups(n / 64, 1, 1);
    }
    enc.copy_buffer_to_buffer(&buf, 0, &read, 0, (n * 4) as u64);
    gpu.queue.submit([enc.finish()]);
    read.slice(..).map_async(wgpu::MapMode::Read, |r| r.expect("map"));
    d.poll(wgpu::PollType::wait_indefinitely()).expect("poll");
    let out: Vec<u32> = read
        .slice(..)
        .get_mapped_range()
        .expect("mapped range")
        .chunks_exact(4)
        .map(|c| u32::from_le_bytes(c.try_into().unwrap()))
        .collect();
    for (i, v) in out.iter().enumerate() {
        assert_eq!(*v, i as u32 * 3 + 1, "element {i}");
    }
}
