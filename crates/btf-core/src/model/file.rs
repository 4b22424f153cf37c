//! Model files (safetensors, `docs/FORMATS.md` "Model file"). Filled in below.
