fn main() {
    let ctx = cuetrack::gpu::GpuContext::new().unwrap();
    let inst = wgpu::Instance::new(wgpu::InstanceDescriptor::new_without_display_handle_from_env());
    let adapters = pollster::block_on(inst.enumerate_adapters(wgpu::Backends::all()));
    for a in adapters {
        println!(
            "{:?} f64={}",
            a.get_info().name,
            a.features().contains(wgpu::Features::SHADER_F64)
        );
    }
    let src = "@group(0) @binding(0) var<storage, read_write> o: array<f64>;\n@compute @workgroup_size(1) fn main() { let x: f64 = 1.0lf; o[0] = sqrt(x * 2.0lf) / 3.0lf; }";
    let m = naga::front::wgsl::parse_str(src);
    println!(
        "parse: {:?}",
        m.as_ref().err().map(|e| e.emit_to_string(src))
    );
    let mut v = naga::valid::Validator::new(
        naga::valid::ValidationFlags::all(),
        naga::valid::Capabilities::FLOAT64,
    );
    println!("valid: {:?}", v.validate(&m.unwrap()).err());
    let _ = ctx;
}
