//! Writing files safely: atomic writes (a temporary file beside the target, flushed and synced,
//! then renamed over it: a crash or an error mid-write leaves the previous file untouched), the
//! temporary files of killed writers cleaned on the next write of the same target, and the
//! checks every command makes on its outputs before it starts ([`check_output`]): never the same
//! file as an input, the extension the format needs, a folder that exists.

use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use crate::error::{Error, Result};

/// The temporary path used while writing `path`.
fn temp_path(path: &Path) -> PathBuf {
    let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    path.with_file_name(format!(".{name}.{}.tmp", std::process::id()))
}

/// The folder `path` is written into ("." for a bare file name).
fn parent_of(path: &Path) -> &Path {
    path.parent().filter(|d| !d.as_os_str().is_empty()).unwrap_or(Path::new("."))
}

/// Removes the temporary files that killed writers of `path` left beside it (`.NAME.PID.tmp`
/// whose process no longer runs; Linux's `/proc` tells). Best effort: errors are ignored.
pub fn clean_stale_temps(path: &Path) {
    let Some(name) = path.file_name().map(|n| n.to_string_lossy().into_owned()) else { return };
    let (prefix, me) = (format!(".{name}."), std::process::id());
    let Ok(entries) = std::fs::read_dir(parent_of(path)) else { return };
    for e in entries.flatten() {
        let file = e.file_name().to_string_lossy().into_owned();
        let Some(pid) = file.strip_prefix(&prefix).and_then(|r| r.strip_suffix(".tmp")) else { continue };
        let Ok(pid) = pid.parse::<u32>() else { continue };
        let alive = pid == me || (Path::new("/proc/self").exists() && Path::new(&format!("/proc/{pid}")).exists());
        if !alive {
            let _ = std::fs::remove_file(e.path());
        }
    }
}

/// Writes `path` atomically with `write`. The folder must exist (an error names it otherwise:
/// a mistyped folder is not created without a word); stale temporaries of `path` are removed.
pub fn write_atomic(
    path: &Path,
    write: impl FnOnce(&mut BufWriter<std::fs::File>) -> std::io::Result<()>,
) -> Result<()> {
    let dir = parent_of(path);
    if !dir.is_dir() {
        return Err(Error::InvalidArgument(format!(
            "cannot write {}: the folder {} does not exist",
            path.display(),
            dir.display()
        )));
    }
    clean_stale_temps(path);
    let tmp = temp_path(path);
    let result = (|| {
        let file = std::fs::File::create(&tmp)?;
        let mut w = BufWriter::with_capacity(1 << 20, file);
        write(&mut w)?;
        w.flush()?;
        let file = w.into_inner().map_err(|e| e.into_error())?;
        file.sync_all()?;
        std::fs::rename(&tmp, path)
    })();
    if let Err(e) = result {
        let _ = std::fs::remove_file(&tmp);
        return Err(Error::io(path, e));
    }
    Ok(())
}

/// Writes `bytes` to `path` atomically.
pub fn write_bytes_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    write_atomic(path, |w| w.write_all(bytes))
}

/// Reads `path` whole if it is a regular file of at most `max` bytes (what it is for names it in
/// the error: "a .npy file"); the buffer is reserved fallibly, so a file the memory cannot hold
/// is an error, not an abort.
pub fn read_limited(path: &Path, max: u64, what: &str) -> Result<Vec<u8>> {
    use std::io::Read;
    let meta = std::fs::metadata(path).map_err(|e| Error::io(path, e))?;
    if !meta.is_file() {
        return Err(Error::InvalidArgument(format!("{} is not a regular file", path.display())));
    }
    if meta.len() > max {
        return Err(Error::InvalidSize(format!(
            "{}: {} bytes; {what} is read up to {max} bytes",
            path.display(),
            meta.len()
        )));
    }
    let mut out = Vec::new();
    out.try_reserve_exact(meta.len() as usize)
        .map_err(|_| Error::InvalidSize(format!("{}: no memory for its {} bytes", path.display(), meta.len())))?;
    // At most `max` (the file may grow while it is read).
    std::fs::File::open(path).and_then(|f| f.take(max).read_to_end(&mut out)).map_err(|e| Error::io(path, e))?;
    Ok(out)
}

/// Creates `dir` (and its parents): the folder a command's `-o DIR` names, which it fills.
pub fn create_output_dir(dir: &Path) -> Result<()> {
    if dir.exists() && !dir.is_dir() {
        return Err(Error::InvalidArgument(format!("{} exists and is not a folder", dir.display())));
    }
    std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))
}

/// What an output file must be.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum OutputKind {
    /// An image: `.png` (tonemapped sRGB) or `.exr` (linear float).
    Image,
    /// A safetensors file (samples or model): `.safetensors`.
    Safetensors,
    /// A `.npy` array.
    Npy,
    /// A BTF for `btf convert`: `.btf` (DFMF) or `.safetensors` (samples).
    BtfOrSamples,
}

impl OutputKind {
    fn extensions(self) -> &'static [&'static str] {
        match self {
            OutputKind::Image => &["png", "exr"],
            OutputKind::Safetensors => &["safetensors"],
            OutputKind::Npy => &["npy"],
            OutputKind::BtfOrSamples => &["btf", "safetensors"],
        }
    }
}

/// Whether `a` and `b` are the same file (same device and inode on Unix; the same canonical
/// path elsewhere). Paths that do not exist are different files.
pub fn same_file(a: &Path, b: &Path) -> bool {
    #[cfg(unix)]
    {
        use std::os::unix::fs::MetadataExt;
        match (std::fs::metadata(a), std::fs::metadata(b)) {
            (Ok(x), Ok(y)) => x.dev() == y.dev() && x.ino() == y.ino(),
            _ => false,
        }
    }
    #[cfg(not(unix))]
    match (a.canonicalize(), b.canonicalize()) {
        (Ok(x), Ok(y)) => x == y,
        _ => false,
    }
}

/// The checks every command makes before it computes anything: `output` has one of `kind`'s
/// extensions, its folder exists, it is not one of `inputs` (a hard link or another spelling of
/// the same file included), and it is not a folder.
pub fn check_output(output: &Path, inputs: &[&Path], kind: OutputKind) -> Result<()> {
    let ext = output.extension().and_then(|e| e.to_str()).map(str::to_ascii_lowercase);
    let allowed = kind.extensions();
    if !ext.as_deref().is_some_and(|e| allowed.contains(&e)) {
        let list: Vec<String> = allowed.iter().map(|e| format!(".{e}")).collect();
        return Err(Error::InvalidArgument(format!(
            "{}: the output must end in {}",
            output.display(),
            list.join(" or ")
        )));
    }
    if output.is_dir() {
        return Err(Error::InvalidArgument(format!("{} is a folder, not a file", output.display())));
    }
    let dir = parent_of(output);
    if !dir.is_dir() {
        return Err(Error::InvalidArgument(format!(
            "cannot write {}: the folder {} does not exist",
            output.display(),
            dir.display()
        )));
    }
    if let Some(input) = inputs.iter().find(|i| same_file(output, i)) {
        return Err(Error::InvalidArgument(format!(
            "the output {} is the input {}: refusing to overwrite it",
            output.display(),
            input.display()
        )));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scratch(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("btf-fs-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    #[test]
    fn outputs_are_checked_before_anything_runs() {
        let d = scratch("check");
        let input = d.join("data.safetensors");
        std::fs::write(&input, b"x").unwrap();
        let link = d.join("link.safetensors");
        std::fs::hard_link(&input, &link).unwrap();
        let same = check_output(&link, &[&input], OutputKind::Safetensors).unwrap_err().to_string();
        assert!(same.contains("is the input"), "{same}");
        let spelled = d.join(".").join("data.safetensors");
        assert!(check_output(&spelled, &[&input], OutputKind::Safetensors).is_err());
        let ext = check_output(&d.join("m.npy"), &[], OutputKind::Safetensors).unwrap_err().to_string();
        assert!(ext.contains(".safetensors"), "{ext}");
        let folder = check_output(&d.join("no/such/m.png"), &[], OutputKind::Image).unwrap_err().to_string();
        assert!(folder.contains("does not exist"), "{folder}");
        check_output(&d.join("new.exr"), &[&input], OutputKind::Image).unwrap();
        assert!(write_bytes_atomic(&d.join("missing/x.bin"), b"x").is_err());
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn stale_temporaries_of_dead_writers_are_removed() {
        let d = scratch("stale");
        let target = d.join("m.ckpt");
        // PID 0 is never a user process; the live writer's own temp and other files stay.
        let dead = d.join(".m.ckpt.0.tmp");
        let other = d.join(".other.0.tmp");
        std::fs::write(&dead, b"old").unwrap();
        std::fs::write(&other, b"keep").unwrap();
        write_bytes_atomic(&target, b"new").unwrap();
        assert!(!dead.exists() && other.exists());
        assert_eq!(std::fs::read(&target).unwrap(), b"new");
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn failed_write_keeps_old_file() {
        let dir = scratch("keep");
        let p = dir.join("a.bin");
        write_bytes_atomic(&p, b"old").unwrap();
        let r = write_atomic(&p, |w| {
            w.write_all(b"partial")?;
            Err(std::io::Error::other("simulated failure"))
        });
        assert!(r.is_err());
        assert_eq!(std::fs::read(&p).unwrap(), b"old");
        assert!(!temp_path(&p).exists());
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
