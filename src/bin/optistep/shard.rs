//! Studies spread over machines: `--shard i/n` runs every n-th point of a study and writes a
//! partial table; `study merge` checks the partial tables belong together and combines them
//! into the table and figure one machine would have written.
//!
//! A partial table is one file, `<stem>.shard-<i>-of-<n>.csv`, written atomically: `# key:
//! value` lines (the study, a key hashing everything that decides its points, the shard, the
//! number of points, and what the figure needs), then the study's CSV with a first column
//! `run`, the point's index in the one-machine order. Shards of one study may share an output
//! folder; the merge sorts rows by `run` and drops the column.

use anyhow::{bail, Context, Result};
use optistep::io::{parse_csv, write_csv_row, OutputFile};
pub use optistep::study::report::Table;
use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};

/// Shard `index` (0-based) of `count`: the points `k` with `k mod count = index`, so every
/// shard gets a spread of cheap and expensive points.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Shard {
    pub index: usize,
    pub count: usize,
}

impl Shard {
    /// `i/n` with `1 <= i <= n` (Slurm's `--array=1-n` and GNU parallel's `{#}` count from 1).
    pub fn parse(text: &str) -> Result<Self> {
        let bad = || anyhow::anyhow!("--shard: expected i/n with 1 <= i <= n, got `{text}`");
        let (i, n) = text.split_once('/').ok_or_else(bad)?;
        let (i, n): (usize, usize) = (
            i.trim().parse().map_err(|_| bad())?,
            n.trim().parse().map_err(|_| bad())?,
        );
        if i == 0 || i > n {
            return Err(bad());
        }
        Ok(Self {
            index: i - 1,
            count: n,
        })
    }

    /// Whether point `k` is this shard's.
    pub fn takes(&self, k: usize) -> bool {
        k % self.count == self.index
    }
}

/// What identifies a study and what its outputs need besides the table.
#[derive(Clone, Debug, PartialEq)]
pub struct Manifest {
    /// `work-precision`, `order`, `stability`
    pub study: String,
    /// the stem of its CSV (`work_precision`)
    pub stem: String,
    /// a hash of everything that decides the study's points and their results
    pub key: String,
    /// how many points the whole study has
    pub points: usize,
    /// what the figure needs (scene name, end time, methods …), one line each
    pub meta: BTreeMap<String, String>,
}

impl Manifest {
    pub fn get(&self, key: &str) -> Result<&str> {
        self.meta
            .get(key)
            .map(String::as_str)
            .with_context(|| format!("the shard has no `{key}` line"))
    }
}

/// Writes shard `shard`'s rows (each with its point index) as `<stem>.shard-<i>-of-<n>.csv`
/// in `out`; returns the path.
pub fn write_partial(
    out: &Path,
    manifest: &Manifest,
    shard: Shard,
    table: &Table,
    runs: &[usize],
) -> Result<PathBuf> {
    let path = out.join(format!(
        "{}.shard-{}-of-{}.csv",
        manifest.stem,
        shard.index + 1,
        shard.count
    ));
    let mut f = OutputFile::create(&path)?;
    writeln!(f, "# study: {}", manifest.study)?;
    writeln!(f, "# stem: {}", manifest.stem)?;
    writeln!(f, "# key: {}", manifest.key)?;
    writeln!(f, "# shard: {}/{}", shard.index + 1, shard.count)?;
    writeln!(f, "# points: {}", manifest.points)?;
    for (k, v) in &manifest.meta {
        if k.contains(':') || v.contains('\n') {
            bail!("internal: meta `{k}` cannot be written on one line");
        }
        writeln!(f, "# {k}: {v}")?;
    }
    write_csv_row(
        &mut f,
        std::iter::once("run").chain(table.header.iter().map(String::as_str)),
    )?;
    for (row, run) in table.rows.iter().zip(runs) {
        let run = run.to_string();
        write_csv_row(
            &mut f,
            std::iter::once(run.as_str()).chain(row.iter().map(String::as_str)),
        )?;
    }
    f.commit()?;
    Ok(path)
}

/// One partial table read back.
struct Partial {
    path: PathBuf,
    manifest: Manifest,
    shard: Shard,
    table: Table,
}

fn read_partial(path: &Path) -> Result<Partial> {
    let name = path.display();
    let text = std::fs::read_to_string(path).with_context(|| format!("cannot read {name}"))?;
    let (mut head, mut body) = (BTreeMap::new(), String::new());
    for line in text.split_inclusive('\n') {
        match line.strip_prefix("# ") {
            Some(kv) if body.is_empty() => {
                let (k, v) = kv.trim_end().split_once(": ").with_context(|| {
                    format!("{name}: `{}` is not a `# key: value` line", kv.trim_end())
                })?;
                head.insert(k.to_string(), v.to_string());
            }
            _ => body.push_str(line),
        }
    }
    let mut take = |k: &str| {
        head.remove(k)
            .with_context(|| format!("{name}: not a shard of a study (no `# {k}:` line)"))
    };
    let (study, stem, key) = (take("study")?, take("stem")?, take("key")?);
    let shard = Shard::parse(&take("shard")?).with_context(|| format!("{name}"))?;
    let points: usize = take("points")?
        .parse()
        .with_context(|| format!("{name}: `points` is not a count"))?;
    let mut records = parse_csv(&body).map_err(|e| anyhow::anyhow!("{name}: {e}"))?;
    if records.is_empty() || records[0].first().map(String::as_str) != Some("run") {
        bail!("{name}: the table does not start with a `run` column");
    }
    let header = records.remove(0).split_off(1);
    Ok(Partial {
        path: path.to_path_buf(),
        manifest: Manifest {
            study,
            stem,
            key,
            points,
            meta: head,
        },
        shard,
        table: Table {
            header,
            rows: records,
        },
    })
}

/// Every partial table in `dirs` (each a folder holding shard files, or a shard file itself),
/// checked to be the shards `1/n … n/n` of one study, combined in the one-machine order.
pub fn merge(dirs: &[PathBuf]) -> Result<(Manifest, Table)> {
    let mut files = Vec::new();
    for d in dirs {
        if d.is_file() {
            files.push(d.clone());
            continue;
        }
        let entries =
            std::fs::read_dir(d).with_context(|| format!("cannot read folder {}", d.display()))?;
        let mut found: Vec<PathBuf> = entries
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| {
                p.file_name()
                    .and_then(|n| n.to_str())
                    .is_some_and(|n| n.contains(".shard-") && n.ends_with(".csv"))
            })
            .collect();
        if found.is_empty() {
            bail!("{}: holds no shard files (*.shard-i-of-n.csv)", d.display());
        }
        found.sort();
        files.append(&mut found);
    }
    if files.is_empty() {
        bail!("merge: name at least one folder of shards");
    }
    let parts = files
        .iter()
        .map(|f| read_partial(f))
        .collect::<Result<Vec<_>>>()?;
    let first = &parts[0];
    for p in &parts[1..] {
        let (a, b) = (&first.manifest, &p.manifest);
        if a.study != b.study {
            bail!(
                "{} is a shard of `{}`, {} of `{}`: shards of different studies cannot be merged",
                first.path.display(),
                a.study,
                p.path.display(),
                b.study
            );
        }
        if a.key != b.key || a.points != b.points || first.table.header != p.table.header {
            bail!(
                "{} and {} are shards of different {} studies (scene, methods, steps or settings differ: keys {} and {})",
                first.path.display(),
                p.path.display(),
                a.study,
                a.key,
                b.key
            );
        }
        if p.shard.count != first.shard.count {
            bail!(
                "{} is shard {}/{} but {} is one of {}: the study was split two ways",
                p.path.display(),
                p.shard.index + 1,
                p.shard.count,
                first.path.display(),
                first.shard.count
            );
        }
    }
    let n = first.shard.count;
    let mut seen = vec![None; n];
    for p in &parts {
        if let Some(other) = seen[p.shard.index].replace(&p.path) {
            bail!(
                "shard {}/{n} is given twice: {} and {}",
                p.shard.index + 1,
                other.display(),
                p.path.display()
            );
        }
    }
    if let Some(missing) = seen.iter().position(Option::is_none) {
        bail!(
            "shard {}/{n} is missing: run it, or name its folder",
            missing + 1
        );
    }
    let mut rows: Vec<(usize, Vec<String>)> = Vec::new();
    for p in &parts {
        for r in &p.table.rows {
            let run: usize = r[0]
                .parse()
                .with_context(|| format!("{}: run `{}` is not an index", p.path.display(), r[0]))?;
            if run >= first.manifest.points || !p.shard.takes(run) {
                bail!(
                    "{}: run {run} does not belong to shard {}/{n}",
                    p.path.display(),
                    p.shard.index + 1
                );
            }
            rows.push((run, r[1..].to_vec()));
        }
    }
    rows.sort_by_key(|r| r.0); // stable: a point's rows keep their order
    let mut covered: Vec<usize> = rows.iter().map(|r| r.0).collect();
    covered.dedup();
    if covered.len() != first.manifest.points {
        bail!(
            "the shards hold {} of the study's {} points: a shard was cut short",
            covered.len(),
            first.manifest.points
        );
    }
    Ok((
        first.manifest.clone(),
        Table {
            header: first.table.header.clone(),
            rows: rows.into_iter().map(|r| r.1).collect(),
        },
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shards_are_one_based_and_checked() {
        assert_eq!(Shard::parse("2/3").unwrap(), Shard { index: 1, count: 3 });
        for bad in ["0/3", "4/3", "x", "1/0", "1/"] {
            assert_eq!(
                Shard::parse(bad).unwrap_err().to_string(),
                format!("--shard: expected i/n with 1 <= i <= n, got `{bad}`")
            );
        }
        let s = Shard::parse("3/3").unwrap();
        assert_eq!(
            (0..7).filter(|&k| s.takes(k)).collect::<Vec<_>>(),
            vec![2, 5]
        );
    }
}
