//! Writing result files: one output-file type and one CSV quoting rule for everything the crate
//! writes (states, statistics, study tables, reference solutions, frames).
//!
//! [`OutputFile`] appears under its name only when complete: it writes to `.NAME.PID.partial`
//! beside the target and renames it on [`OutputFile::commit`], so a killed run never leaves a
//! file that looks finished. Targets that are not regular files are written in place instead
//! — a FIFO, a device, `/dev/stdout` — since renaming over them would replace the node (or
//! the link) by a regular file; `-` means standard output; a symbolic link to a regular file
//! is followed and the file it names is replaced atomically, the link kept. Every error names
//! the file.

use std::borrow::Cow;
use std::fs::{File, OpenOptions};
use std::io::{self, BufWriter, Write};
use std::path::{Path, PathBuf};

/// Where an [`OutputFile`] goes.
#[derive(Debug)]
enum Target {
    /// Written to `temp`, renamed to `path` on commit.
    Atomic { temp: PathBuf, path: PathBuf },
    /// A FIFO, device or other non-regular file, written where it is.
    InPlace { path: PathBuf },
    /// Standard output (`-`).
    Stdout,
}

/// A result file: atomic for regular files, in place for special ones, `-` for stdout.
///
/// ```
/// use std::io::Write;
/// let dir = std::env::temp_dir().join(format!("optistep-doc-{}", std::process::id()));
/// std::fs::create_dir_all(&dir).unwrap();
/// let path = dir.join("table.csv");
/// let mut f = optistep::io::OutputFile::create(&path).unwrap();
/// writeln!(f, "a,b").unwrap();
/// assert!(!path.exists()); // not until it is complete
/// f.commit().unwrap();
/// assert_eq!(std::fs::read_to_string(&path).unwrap(), "a,b\n");
/// # std::fs::remove_dir_all(&dir).unwrap();
/// ```
pub struct OutputFile {
    target: Target,
    writer: Option<BufWriter<Box<dyn Write + Send>>>,
}

impl std::fmt::Debug for OutputFile {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("OutputFile")
            .field("target", &self.target)
            .finish()
    }
}

/// An I/O error that names the file.
fn named(path: &Path, action: &str, e: io::Error) -> io::Error {
    // A reader that went away is a broken pipe only for standard output, where the CLI ends
    // quietly; for a named file it is a failed write like any other.
    let kind = match e.kind() {
        io::ErrorKind::BrokenPipe => io::ErrorKind::Other,
        k => k,
    };
    io::Error::new(kind, format!("cannot {action} {}: {e}", path.display()))
}

impl OutputFile {
    /// Opens `path` for writing (see the [module docs](self) for which kind of write).
    pub fn create(path: &Path) -> io::Result<Self> {
        if path.as_os_str() == "-" {
            return Ok(Self {
                target: Target::Stdout,
                writer: Some(BufWriter::new(Box::new(io::stdout()))),
            });
        }
        if let Ok(meta) = std::fs::metadata(path) {
            if !meta.is_file() {
                if meta.is_dir() {
                    return Err(named(path, "write", io::Error::other("it is a directory")));
                }
                let file = OpenOptions::new()
                    .write(true)
                    .open(path)
                    .map_err(|e| named(path, "open", e))?;
                return Ok(Self {
                    target: Target::InPlace {
                        path: path.to_path_buf(),
                    },
                    writer: Some(BufWriter::new(Box::new(file))),
                });
            }
        }
        let path = resolve_links(path);
        let name = path
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        // The process id keeps two writers of one file (shards finishing a shared reference
        // together) from writing into one temporary; the last rename wins, whole.
        let temp = path.with_file_name(format!(".{name}.{}.partial", std::process::id()));
        let file = File::create(&temp).map_err(|e| named(&temp, "create", e))?;
        Ok(Self {
            target: Target::Atomic { temp, path },
            writer: Some(BufWriter::new(Box::new(file))),
        })
    }

    /// The file's name as given (`-` for standard output).
    pub fn path(&self) -> &Path {
        match &self.target {
            Target::Atomic { path, .. } | Target::InPlace { path } => path,
            Target::Stdout => Path::new("-"),
        }
    }

    /// Whether this is standard output.
    pub fn is_stdout(&self) -> bool {
        matches!(self.target, Target::Stdout)
    }

    /// Pushes what has been written so far to the file (the partial file, for an atomic one):
    /// a run that is killed later still leaves every row written before this call.
    pub fn flush_rows(&mut self) -> io::Result<()> {
        self.flush()
    }

    /// Completes the file: flushes it, syncs it, and (atomic files) renames it into place.
    pub fn commit(mut self) -> io::Result<()> {
        let writer = self.writer.take();
        let target = std::mem::replace(&mut self.target, Target::Stdout);
        let path = match &target {
            Target::Atomic { temp, .. } => temp.clone(),
            Target::InPlace { path } => path.clone(),
            Target::Stdout => PathBuf::from("standard output"),
        };
        if let Some(w) = writer {
            let inner = w
                .into_inner()
                .map_err(|e| named(&path, "write", e.into_error()))?;
            drop(inner);
        }
        if let Target::Atomic { temp, path } = target {
            File::open(&temp)
                .and_then(|f| f.sync_all())
                .map_err(|e| named(&temp, "write", e))?;
            std::fs::rename(&temp, &path).map_err(|e| {
                let _ = std::fs::remove_file(&temp);
                named(&path, "rename a finished file to", e)
            })?;
        }
        Ok(())
    }
}

impl Write for OutputFile {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        let path = self.path().to_path_buf();
        let stdout = self.is_stdout();
        let w = self
            .writer
            .as_mut()
            .ok_or_else(|| io::Error::other("write after commit"))?;
        w.write(buf)
            .map_err(|e| if stdout { e } else { named(&path, "write", e) })
    }

    fn flush(&mut self) -> io::Result<()> {
        let path = self.path().to_path_buf();
        let stdout = self.is_stdout();
        match self.writer.as_mut() {
            Some(w) => w
                .flush()
                .map_err(|e| if stdout { e } else { named(&path, "write", e) }),
            None => Ok(()),
        }
    }
}

impl Drop for OutputFile {
    fn drop(&mut self) {
        if let (Some(_), Target::Atomic { temp, .. }) = (&self.writer, &self.target) {
            let _ = std::fs::remove_file(temp);
        }
    }
}

/// The regular file a chain of symbolic links names (the path itself if it is no link).
fn resolve_links(path: &Path) -> PathBuf {
    let mut p = path.to_path_buf();
    for _ in 0..40 {
        match std::fs::read_link(&p) {
            Ok(target) => {
                p = if target.is_absolute() {
                    target
                } else {
                    p.parent().unwrap_or(Path::new(".")).join(target)
                };
            }
            Err(_) => break,
        }
    }
    p
}

/// A CSV field under RFC 4180's one rule: quoted (with `"` doubled) when it holds a comma, a
/// quote or a line break, as is otherwise.
///
/// ```
/// use optistep::io::csv_field;
/// assert_eq!(csv_field("ok"), "ok");
/// assert_eq!(csv_field("newmark(beta=0.25, gamma=0.5)"), "\"newmark(beta=0.25, gamma=0.5)\"");
/// assert_eq!(csv_field("say \"hi\""), "\"say \"\"hi\"\"\"");
/// ```
pub fn csv_field(s: &str) -> Cow<'_, str> {
    if s.contains([',', '"', '\n', '\r']) {
        Cow::Owned(format!("\"{}\"", s.replace('"', "\"\"")))
    } else {
        Cow::Borrowed(s)
    }
}

/// An `f64` that reads back bit-identically, compact at both ends of the range.
///
/// ```
/// use optistep::io::Num;
/// assert_eq!(Num(0.1).to_string(), "0.1");
/// assert_eq!(Num(2.5e-7).to_string(), "2.5e-7");
/// ```
pub struct Num(pub f64);

impl std::fmt::Display for Num {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let v = self.0;
        let a = v.abs();
        if a == 0.0 || (1e-5..1e16).contains(&a) || !v.is_finite() {
            write!(f, "{v}")
        } else {
            write!(f, "{v:e}")
        }
    }
}

/// Writes a CSV table — a header and rows of already formatted fields, each quoted by
/// [`csv_field`] — to `path`, atomically.
pub fn write_csv(path: &Path, header: &[&str], rows: &[Vec<String>]) -> io::Result<()> {
    let mut f = OutputFile::create(path)?;
    write_csv_row(&mut f, header.iter().copied())?;
    for r in rows {
        write_csv_row(&mut f, r.iter().map(String::as_str))?;
    }
    f.commit()
}

/// Reads CSV written by [`write_csv`]: fields separated by commas, a field quoted by
/// [`csv_field`]'s rule (`"…"`, a quote inside doubled, commas and newlines allowed) read back
/// as written. Every record must have as many fields as the first; the error names the line.
///
/// ```
/// use optistep::io::parse_csv;
/// let t = parse_csv("a,b\n1,\"x, \"\"y\"\"\"\n").unwrap();
/// assert_eq!(t, vec![vec!["a", "b"], vec!["1", "x, \"y\""]]);
/// ```
pub fn parse_csv(text: &str) -> Result<Vec<Vec<String>>, String> {
    let (mut records, mut record, mut field) = (Vec::new(), Vec::new(), String::new());
    let (mut quoted, mut line, mut start_line) = (false, 1usize, 1usize);
    let mut chars = text.chars().peekable();
    while let Some(c) = chars.next() {
        match (quoted, c) {
            (true, '"') if chars.peek() == Some(&'"') => {
                chars.next();
                field.push('"');
            }
            (true, '"') => quoted = false,
            (false, '"') if field.is_empty() => quoted = true,
            (false, ',') => record.push(std::mem::take(&mut field)),
            (false, '\n') => {
                record.push(std::mem::take(&mut field));
                records.push(std::mem::take(&mut record));
                line += 1;
                start_line = line;
            }
            (false, '\r') if chars.peek() == Some(&'\n') => {}
            (_, c) => {
                if c == '\n' {
                    line += 1;
                }
                field.push(c);
            }
        }
    }
    if quoted {
        return Err(format!("line {start_line}: a quoted field is not closed"));
    }
    if !field.is_empty() || !record.is_empty() {
        record.push(field);
        records.push(record);
    }
    if let Some(width) = records.first().map(Vec::len) {
        if let Some(k) = records.iter().position(|r| r.len() != width) {
            return Err(format!(
                "line {}: {} fields, the header has {width}",
                k + 1,
                records[k].len()
            ));
        }
    }
    Ok(records)
}

/// FNV-1a (64 bits) of `bytes`: the content hash of fingerprints and cache keys — stable
/// across runs, platforms and versions, unlike `std`'s hasher.
pub fn fnv1a(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325, |h, &b| {
        (h ^ b as u64).wrapping_mul(0x0100_0000_01b3)
    })
}

/// Writes one CSV row of fields, quoting each by [`csv_field`].
pub fn write_csv_row<'a>(
    w: &mut impl Write,
    fields: impl IntoIterator<Item = &'a str>,
) -> io::Result<()> {
    let mut first = true;
    for field in fields {
        if !first {
            w.write_all(b",")?;
        }
        first = false;
        w.write_all(csv_field(field).as_bytes())?;
    }
    w.write_all(b"\n")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numbers_round_trip() {
        for v in [
            0.0,
            -0.0,
            1.0,
            0.1,
            1.0 / 3.0,
            1e-300,
            6.02e23,
            -2.5e-7,
            f64::MAX,
            f64::MIN_POSITIVE,
            123456.789,
        ] {
            let s = Num(v).to_string();
            assert_eq!(s.parse::<f64>().unwrap().to_bits(), v.to_bits(), "{s}");
        }
    }

    fn temp_dir(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("optistep-io-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    #[test]
    fn a_symlink_is_followed_and_kept() {
        let d = temp_dir("link");
        let real = d.join("real.csv");
        std::fs::write(&real, "old\n").unwrap();
        let link = d.join("link.csv");
        std::os::unix::fs::symlink("real.csv", &link).unwrap();
        let mut f = OutputFile::create(&link).unwrap();
        writeln!(f, "new").unwrap();
        f.commit().unwrap();
        assert!(std::fs::symlink_metadata(&link)
            .unwrap()
            .file_type()
            .is_symlink());
        assert_eq!(std::fs::read_to_string(&real).unwrap(), "new\n");
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn an_abandoned_file_leaves_nothing() {
        let d = temp_dir("abandon");
        let path = d.join("x.csv");
        {
            let mut f = OutputFile::create(&path).unwrap();
            writeln!(f, "partial").unwrap();
            f.flush_rows().unwrap();
            assert_eq!(
                std::fs::read_to_string(d.join(format!(".x.csv.{}.partial", std::process::id())))
                    .unwrap(),
                "partial\n"
            );
        }
        assert!(std::fs::read_dir(&d).unwrap().next().is_none());
        std::fs::remove_dir_all(&d).unwrap();
    }
}
