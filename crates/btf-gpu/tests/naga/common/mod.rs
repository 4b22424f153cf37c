//! Helpers of the naga tests (`shaders_naga.rs`, `render_naga.rs`): parse and validate a
//! composed shader with every flag, look up its constants and bindings, and compare host structs
//! with their WGSL twins (size and member offsets).

#![allow(dead_code, reason = "each naga test file uses its own subset of the helpers")]

use btf_gpu::shaders::Composed;
use naga::valid::{Capabilities, ValidationFlags, Validator};

/// Parses and validates (all validation flags, all capabilities), or panics with naga's report
/// and the `shaders/` file and line.
pub(crate) fn validate(c: &Composed) -> naga::Module {
    let located = |loc: Option<naga::SourceLocation>| {
        loc.and_then(|l| c.locate(l.line_number as usize))
            .map(|(file, line)| format!("at {file}:{line}"))
            .unwrap_or_else(|| "(no location)".into())
    };
    let module = naga::front::wgsl::parse_str(&c.source).unwrap_or_else(|e| {
        panic!("{}: WGSL parse error {}\n{}", c.label, located(e.location(&c.source)), e.emit_to_string(&c.source))
    });
    if let Err(e) = Validator::new(ValidationFlags::all(), Capabilities::all()).validate(&module) {
        panic!(
            "{}: naga validation error {}\n{}",
            c.label,
            located(e.location(&c.source)),
            e.emit_to_string(&c.source)
        );
    }
    module
}

/// A WGSL struct name, the host twin's size, and its member names and byte offsets in
/// declaration order.
pub(crate) type HostLayout = (&'static str, usize, Vec<(&'static str, usize)>);

/// The [`HostLayout`] of a host struct whose fields carry the WGSL members' names:
/// `host_layout!(GpuQuery { pos, view, light })` for a WGSL struct of the same name,
/// `host_layout!("PlanePoint" = GpuPlanePoint { cell, frac })` for one named otherwise.
macro_rules! host_layout {
    ($wgsl:literal = $host:ty { $($field:ident),* $(,)? }) => {
        ($wgsl, ::std::mem::size_of::<$host>(), vec![$((stringify!($field), ::std::mem::offset_of!($host, $field))),*])
    };
    ($host:ident { $($field:ident),* $(,)? }) => {
        (
            stringify!($host),
            ::std::mem::size_of::<$host>(),
            vec![$((stringify!($field), ::std::mem::offset_of!($host, $field))),*],
        )
    };
}
pub(crate) use host_layout;

/// Each host layout's size and members against the struct of that name in `m`.
#[track_caller]
pub(crate) fn check_layouts(m: &naga::Module, layouts: &[HostLayout]) {
    for (name, size, members) in layouts {
        let ty = m
            .types
            .iter()
            .find(|(_, t)| t.name.as_deref() == Some(*name))
            .unwrap_or_else(|| panic!("no struct {name} in the composed shader"))
            .1;
        let naga::TypeInner::Struct { members: wgsl, span } = &ty.inner else {
            panic!("{name} is not a struct");
        };
        assert_eq!(*span as usize, *size, "{name}: naga span {span} bytes, host struct {size} bytes");
        let wgsl: Vec<(&str, usize)> =
            wgsl.iter().map(|m| (m.name.as_deref().unwrap_or("?"), m.offset as usize)).collect();
        assert_eq!(&wgsl, members, "{name}: WGSL members (left) vs host members (right), name and byte offset");
    }
}

/// The literal a module-scope constant is initialised with.
fn literal(m: &naga::Module, name: &str) -> naga::Literal {
    let (_, c) = m
        .constants
        .iter()
        .find(|(_, c)| c.name.as_deref() == Some(name))
        .unwrap_or_else(|| panic!("no constant {name}"));
    match m.global_expressions[c.init] {
        naga::Expression::Literal(l) => l,
        ref e => panic!("{name} is {e:?}, not a literal"),
    }
}

/// A `u32` constant's value.
pub(crate) fn u32_constant(m: &naga::Module, name: &str) -> u32 {
    match literal(m, name) {
        naga::Literal::U32(v) => v,
        l => panic!("{name} is {l:?}, not a u32 literal"),
    }
}

/// An `f32` constant's value.
pub(crate) fn f32_constant(m: &naga::Module, name: &str) -> f32 {
    match literal(m, name) {
        naga::Literal::F32(v) => v,
        l => panic!("{name} is {l:?}, not an f32 literal"),
    }
}

/// Every bound global variable's name and binding number, by binding number.
pub(crate) fn bindings(m: &naga::Module) -> Vec<(String, u32)> {
    let mut b: Vec<(String, u32)> = m
        .global_variables
        .iter()
        .filter_map(|(_, g)| g.binding.as_ref().map(|b| (g.name.clone().unwrap_or_default(), b.binding)))
        .collect();
    b.sort_by_key(|(_, n)| *n);
    b
}

/// `(name, binding)` pairs as [`bindings`] returns them.
pub(crate) fn owned_bindings(v: &[(&str, u32)]) -> Vec<(String, u32)> {
    v.iter().map(|(n, b)| (n.to_string(), *b)).collect()
}
