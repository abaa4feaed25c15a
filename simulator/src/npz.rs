//! MDP files that Python writes: NumPy `.npz` archives (`docs/mdp-format.md`).
//!
//! The transition matrix is a CSR matrix of shape (S·A, S), row `s * A + a`, in the arrays
//! scipy.sparse's `save_npz` writes (`data`, `indices`, `indptr`, `shape`, `format`); beside it
//! `phi` (S·A × k), `p0` (S), `gamma` (a scalar), and optional `state_names`, `action_names`,
//! `feature_names` (string arrays). Archives may be stored or deflated (`savez_compressed`).
//! Everything is checked as the TOML reader checks it, with the array or row named.

use crate::error::Error;
use crate::mdp::{Mdp, MdpBuilder};
use npyz::{DType, NpyFile, TypeStr, WriterBuilder};
use std::io::{BufReader, BufWriter, Read, Seek, Write};
use std::path::Path;

/// The optional state, action and feature names of a model.
type Names = (
    Option<Vec<String>>,
    Option<Vec<String>>,
    Option<Vec<String>>,
);

/// The arrays of a model, as read.
struct Arrays {
    data: Vec<f64>,
    indices: Vec<i64>,
    indptr: Vec<i64>,
    shape: Vec<i64>,
    phi: (Vec<f64>, Vec<u64>),
    p0: Vec<f64>,
    gamma: f64,
}

/// An error about `file`, not tied to a line.
fn invalid(file: &Path, message: String) -> Error {
    Error::Invalid {
        file: file.display().to_string(),
        line: None,
        message,
    }
}

/// Reads the MDP in the `.npz` archive at `path`, refusing files over the MDP size limit.
pub fn read(path: &Path) -> Result<Mdp, Error> {
    let io = |source| Error::Io {
        path: path.to_path_buf(),
        source,
    };
    let limit = irle_common::files::limits::MDP;
    let file = std::fs::File::open(path).map_err(io)?;
    let metadata = file.metadata().map_err(io)?;
    if !metadata.is_file() || metadata.len() > limit {
        return Err(invalid(
            path,
            format!("not a file of at most {limit} bytes (an MDP archive)"),
        ));
    }
    let mut zip = zip::ZipArchive::new(BufReader::new(file))
        .map_err(|e| invalid(path, format!("not a NumPy .npz (zip) archive: {e}")))?;
    let arrays = read_arrays(&mut zip, path, limit)?;
    let mut names = |name: &str| optional_strings(&mut zip, path, name, limit);
    let names = (
        names("state_names")?,
        names("action_names")?,
        names("feature_names")?,
    );
    build(path, arrays, names)
}

/// The arrays of the model in `zip`.
fn read_arrays<R: Read + Seek>(
    zip: &mut zip::ZipArchive<R>,
    path: &Path,
    limit: u64,
) -> Result<Arrays, Error> {
    if let Some(format) = optional_strings(zip, path, "format", limit)?
        && format.first().map(String::as_str) != Some("csr")
    {
        return Err(invalid(
            path,
            format!(
                "format is {format:?}: the transition matrix must be CSR (scipy.sparse.csr_matrix)"
            ),
        ));
    }
    let gamma = floats(zip, path, "gamma", limit)?.0;
    if gamma.len() != 1 {
        return Err(invalid(
            path,
            format!("gamma has {} values, not 1", gamma.len()),
        ));
    }
    Ok(Arrays {
        data: floats(zip, path, "data", limit)?.0,
        indices: integers(zip, path, "indices", limit)?,
        indptr: integers(zip, path, "indptr", limit)?,
        shape: integers(zip, path, "shape", limit)?,
        phi: floats(zip, path, "phi", limit)?,
        p0: floats(zip, path, "p0", limit)?.0,
        gamma: gamma[0],
    })
}

/// Array `name` (if the archive has it), read whole into memory first: element by element
/// through the zip reader, a million states took 3 s to load, from memory 0.5 s.
fn open<R: Read + Seek>(
    zip: &mut zip::ZipArchive<R>,
    path: &Path,
    name: &str,
    limit: u64,
) -> Result<Option<NpyFile<std::io::Cursor<Vec<u8>>>>, Error> {
    let mut entry = match zip.by_name(&npyz::npz::file_name_from_array_name(name)) {
        Ok(entry) => entry,
        Err(zip::result::ZipError::FileNotFound) => return Ok(None),
        Err(e) => return Err(invalid(path, format!("array {name}: {e}"))),
    };
    if entry.size() > limit {
        return Err(invalid(
            path,
            format!("array {name} is larger than {limit} bytes"),
        ));
    }
    let mut bytes = Vec::with_capacity(entry.size() as usize);
    entry
        .read_to_end(&mut bytes)
        .map_err(|e| invalid(path, format!("array {name}: {e}")))?;
    NpyFile::new(std::io::Cursor::new(bytes))
        .map(Some)
        .map_err(|e| invalid(path, format!("array {name}: not a NumPy array: {e}")))
}

/// A required array of floats (float64 or float32), with its shape.
fn floats<R: Read + Seek>(
    zip: &mut zip::ZipArchive<R>,
    path: &Path,
    name: &str,
    limit: u64,
) -> Result<(Vec<f64>, Vec<u64>), Error> {
    let array = open(zip, path, name, limit)?
        .ok_or_else(|| invalid(path, format!("the archive has no array {name}")))?;
    let (descr, shape) = (array.dtype().descr(), array.shape().to_vec());
    let fortran = array.order() == npyz::Order::Fortran;
    let failed = |e: std::io::Error| invalid(path, format!("array {name} ({descr}): {e}"));
    let values = match descr
        .trim_matches('\'')
        .trim_start_matches(['<', '>', '=', '|'])
    {
        "f8" => array.into_vec::<f64>().map_err(failed)?,
        "f4" => array
            .into_vec::<f32>()
            .map_err(failed)?
            .into_iter()
            .map(f64::from)
            .collect(),
        other => {
            return Err(invalid(
                path,
                format!("array {name} holds {other}, not float64 or float32"),
            ));
        }
    };
    if let Some(at) = values.iter().position(|v| !v.is_finite()) {
        return Err(invalid(
            path,
            format!("array {name} has {} at index {at}", values[at]),
        ));
    }
    match shape[..] {
        [rows, columns] if fortran => Ok((row_major(&values, rows, columns), shape)),
        [_, _, _, ..] if fortran => Err(invalid(
            path,
            format!("array {name} has {} axes in Fortran order", shape.len()),
        )),
        _ => Ok((values, shape)),
    }
}

/// The `rows` × `columns` matrix stored column by column in `values`, row by row.
fn row_major(values: &[f64], rows: u64, columns: u64) -> Vec<f64> {
    let (rows, columns) = (rows as usize, columns as usize);
    (0..rows * columns)
        .map(|at| values[(at % columns) * rows + at / columns])
        .collect()
}

/// A required array of integers (int32, int64 or their unsigned kinds), as i64.
fn integers<R: Read + Seek>(
    zip: &mut zip::ZipArchive<R>,
    path: &Path,
    name: &str,
    limit: u64,
) -> Result<Vec<i64>, Error> {
    let array = open(zip, path, name, limit)?
        .ok_or_else(|| invalid(path, format!("the archive has no array {name}")))?;
    let descr = array.dtype().descr();
    let failed = |e: std::io::Error| invalid(path, format!("array {name} ({descr}): {e}"));
    Ok(
        match descr
            .trim_matches('\'')
            .trim_start_matches(['<', '>', '=', '|'])
        {
            "i8" => array.into_vec::<i64>().map_err(failed)?,
            "i4" => widen(array.into_vec::<i32>().map_err(failed)?),
            "u4" => widen(array.into_vec::<u32>().map_err(failed)?),
            "u8" => array
                .into_vec::<u64>()
                .map_err(failed)?
                .into_iter()
                .map(|v| i64::try_from(v).unwrap_or(i64::MAX))
                .collect(),
            other => {
                return Err(invalid(
                    path,
                    format!("array {name} holds {other}, not int32 or int64"),
                ));
            }
        },
    )
}

/// Integers widened to i64.
fn widen<T: Into<i64>>(values: Vec<T>) -> Vec<i64> {
    values.into_iter().map(Into::into).collect()
}

/// An optional array of strings (NumPy `U` unicode or `S` bytes).
fn optional_strings<R: Read + Seek>(
    zip: &mut zip::ZipArchive<R>,
    path: &Path,
    name: &str,
    limit: u64,
) -> Result<Option<Vec<String>>, Error> {
    let Some(array) = open(zip, path, name, limit)? else {
        return Ok(None);
    };
    let descr = array.dtype().descr();
    let failed = |e: std::io::Error| invalid(path, format!("array {name} ({descr}): {e}"));
    let kind = descr
        .trim_matches('\'')
        .trim_start_matches(['<', '>', '=', '|'])
        .chars()
        .next();
    Ok(Some(match kind {
        Some('U') => array.into_vec::<String>().map_err(failed)?,
        Some('S') => array
            .into_vec::<Vec<u8>>()
            .map_err(failed)?
            .into_iter()
            .map(|b| {
                String::from_utf8_lossy(&b)
                    .trim_end_matches('\0')
                    .to_string()
            })
            .collect(),
        _ => {
            return Err(invalid(
                path,
                format!("array {name} holds {descr}, not strings"),
            ));
        }
    }))
}

/// Names from the archive, else `prefix` and an index from `first`.
fn names_or(given: Option<Vec<String>>, count: usize, prefix: &str, first: usize) -> Vec<String> {
    given.unwrap_or_else(|| {
        (first..first + count)
            .map(|i| format!("{prefix}{i}"))
            .collect()
    })
}

/// Checks the shapes and the CSR structure, then builds (and validates) the MDP.
fn build(path: &Path, arrays: Arrays, names: Names) -> Result<Mdp, Error> {
    let fail = |message: String| invalid(path, message);
    let [rows, states] = arrays.shape[..] else {
        return Err(fail(format!(
            "shape has {} entries, not 2",
            arrays.shape.len()
        )));
    };
    if states <= 0 || rows <= 0 || rows % states != 0 {
        return Err(fail(format!(
            "shape ({rows}, {states}): the matrix has one row per (state, action), states × actions rows"
        )));
    }
    let (rows, states) = (rows as usize, states as usize);
    let actions = rows / states;
    let k = match arrays.phi.1[..] {
        [r, k] if r as usize == rows && k > 0 => k as usize,
        ref other => {
            return Err(fail(format!(
                "phi has shape {other:?}, not ({rows}, k) for k features"
            )));
        }
    };
    check_csr(&arrays, rows, states).map_err(fail)?;
    let (state_names, action_names, feature_names) = names;
    let state_names = names_or(state_names, states, "s", 0);
    let action_names = names_or(action_names, actions, "a", 0);
    let feature_names = names_or(feature_names, k, "f", 1);
    for (what, list, count) in [
        ("state_names", &state_names, states),
        ("action_names", &action_names, actions),
        ("feature_names", &feature_names, k),
    ] {
        if list.len() != count {
            return Err(fail(format!("{what} has {} names for {count}", list.len())));
        }
    }
    let source = path.display().to_string();
    let mut builder = MdpBuilder::new(
        &source,
        arrays.gamma,
        state_names,
        action_names,
        feature_names,
    );
    let mut successors = Vec::new();
    for row in 0..rows {
        let span = arrays.indptr[row] as usize..arrays.indptr[row + 1] as usize;
        successors.clear();
        successors.extend(
            arrays.indices[span.clone()]
                .iter()
                .zip(&arrays.data[span])
                .map(|(t, p)| (*t as usize, *p)),
        );
        builder.push_row(&successors, &arrays.phi.0[row * k..(row + 1) * k]);
    }
    builder.build(arrays.p0)
}

/// The CSR arrays agree with each other and the shape (`indptr` rises from 0 to the number of
/// entries, every index is a state).
fn check_csr(arrays: &Arrays, rows: usize, states: usize) -> Result<(), String> {
    let nnz = arrays.data.len();
    if arrays.indices.len() != nnz {
        return Err(format!(
            "indices has {} entries, data {nnz}",
            arrays.indices.len()
        ));
    }
    if arrays.indptr.len() != rows + 1 {
        return Err(format!(
            "indptr has {} entries for {rows} rows (needs rows + 1)",
            arrays.indptr.len()
        ));
    }
    if arrays.indptr[0] != 0 || arrays.indptr[rows] != nnz as i64 {
        return Err(format!(
            "indptr runs from {} to {}, not from 0 to the {nnz} entries",
            arrays.indptr[0], arrays.indptr[rows]
        ));
    }
    if let Some(row) = (0..rows).find(|&r| arrays.indptr[r + 1] < arrays.indptr[r]) {
        return Err(format!("indptr decreases at row {row}"));
    }
    if let Some(at) = arrays
        .indices
        .iter()
        .position(|&t| t < 0 || t as usize >= states)
    {
        return Err(format!(
            "indices[{at}] = {} is not a state below {states}",
            arrays.indices[at]
        ));
    }
    Ok(())
}

/// The arrays of `mdp` in the order [`read`] takes them.
fn write_arrays<W: Write + Seek>(mdp: &Mdp, zip: &mut zip::ZipWriter<W>) -> std::io::Result<()> {
    let (states, actions, k) = (mdp.n_states(), mdp.n_actions(), mdp.n_features());
    let rows = states * actions;
    let (mut data, mut indices, mut indptr) = (Vec::new(), Vec::new(), vec![0i64]);
    data.reserve(rows * 4);
    indices.reserve(rows * 4);
    indptr.reserve(rows);
    let mut phi = Vec::with_capacity(rows * k);
    for s in 0..states {
        for a in 0..actions {
            let (next, p) = mdp.successors(s, a);
            indices.extend(next.iter().map(|t| i64::from(*t)));
            data.extend_from_slice(p);
            indptr.push(indices.len() as i64);
            phi.extend_from_slice(mdp.features(s, a));
        }
    }
    let shape = [rows as i64, states as i64];
    numbers(zip, "data", &[data.len() as u64], &data)?;
    // int32 where it fits, as scipy.sparse writes them.
    match (narrow(&indices), narrow(&indptr)) {
        (Some(indices), Some(indptr)) => index_arrays(zip, &indices, &indptr)?,
        _ => index_arrays(zip, &indices, &indptr)?,
    }
    numbers(zip, "shape", &[2], &shape)?;
    numbers(zip, "phi", &[rows as u64, k as u64], &phi)?;
    numbers(zip, "p0", &[states as u64], mdp.initial())?;
    numbers(zip, "gamma", &[], &[mdp.gamma()])?;
    strings(zip, "format", &["csr".to_string()])?;
    strings(zip, "state_names", mdp.state_names())?;
    strings(zip, "action_names", mdp.action_names())?;
    strings(zip, "feature_names", mdp.feature_names())
}

/// Entries are stored, not deflated, as `np.savez` writes them: an archive loads at the speed
/// of reading it (deflate made loading a million states take 4.5 s).
fn stored() -> zip::write::FileOptions {
    zip::write::FileOptions::default()
        .compression_method(zip::CompressionMethod::Stored)
        .large_file(true)
}

/// Writes array `name` of `shape` holding `values`.
fn numbers<W: Write + Seek, T: npyz::AutoSerialize + Clone>(
    zip: &mut zip::ZipWriter<W>,
    name: &str,
    shape: &[u64],
    values: &[T],
) -> std::io::Result<()> {
    zip.start_file(npyz::npz::file_name_from_array_name(name), stored())?;
    let mut writer = npyz::WriteOptions::new()
        .default_dtype()
        .shape(shape)
        .writer(&mut *zip)
        .begin_nd()?;
    writer.extend(values.iter().cloned())?;
    writer.finish()
}

/// Writes the CSR `indices` and `indptr` arrays.
fn index_arrays<W: Write + Seek, T: npyz::AutoSerialize + Clone>(
    zip: &mut zip::ZipWriter<W>,
    indices: &[T],
    indptr: &[T],
) -> std::io::Result<()> {
    numbers(zip, "indices", &[indices.len() as u64], indices)?;
    numbers(zip, "indptr", &[indptr.len() as u64], indptr)
}

/// The values as int32, if they all fit.
fn narrow(values: &[i64]) -> Option<Vec<i32>> {
    values.iter().map(|v| i32::try_from(*v).ok()).collect()
}

/// Writes array `name` of strings as NumPy unicode (`<U` as wide as the longest).
fn strings<W: Write + Seek>(
    zip: &mut zip::ZipWriter<W>,
    name: &str,
    values: &[String],
) -> std::io::Result<()> {
    let width = values
        .iter()
        .map(|v| v.chars().count())
        .max()
        .unwrap_or(0)
        .max(1);
    let dtype = format!("<U{width}")
        .parse::<TypeStr>()
        .map_err(|e| std::io::Error::other(e.to_string()))?;
    zip.start_file(npyz::npz::file_name_from_array_name(name), stored())?;
    let mut writer = npyz::WriteOptions::<str>::new()
        .dtype(DType::Plain(dtype))
        .shape(&[values.len() as u64])
        .writer(&mut *zip)
        .begin_nd()?;
    for value in values {
        writer.push(value.as_str())?;
    }
    writer.finish()
}

/// Writes `mdp` to `path` as a `.npz` archive that [`read`] and numpy read.
pub fn write(mdp: &Mdp, path: &Path) -> Result<(), Error> {
    let io = |source| Error::Io {
        path: path.to_path_buf(),
        source,
    };
    let file = std::fs::File::create(path).map_err(io)?;
    let mut zip = zip::ZipWriter::new(BufWriter::new(file));
    write_arrays(mdp, &mut zip).map_err(io)?;
    let mut out = zip
        .finish()
        .map_err(|e| io(std::io::Error::other(e.to_string())))?;
    out.flush().map_err(io)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scratch(name: &str) -> std::path::PathBuf {
        let dir = std::env::temp_dir().join(format!("irle-npz-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        dir.join(name)
    }

    #[test]
    fn a_model_round_trips_through_npz_exactly() {
        let mdp = crate::gridworld::gridworld(5, 3, 0.9, 7).unwrap();
        let path = scratch("grid.npz");
        write(&mdp, &path).unwrap();
        let back = read(&path).unwrap();
        assert_eq!(back.to_toml(), mdp.to_toml());
    }

    /// A copy at `copy` of the archive at `path`, every array but `phi`, open for more.
    fn without_phi(path: &Path, copy: &Path) -> zip::ZipWriter<std::fs::File> {
        let mut zip = zip::ZipArchive::new(std::fs::File::open(path).unwrap()).unwrap();
        let mut out = zip::ZipWriter::new(std::fs::File::create(copy).unwrap());
        for i in 0..zip.len() {
            let entry = zip.by_index(i).unwrap();
            if entry.name() != "phi.npy" {
                out.raw_copy_file(entry).unwrap();
            }
        }
        out
    }

    /// A `.npy` of the `rows` × `columns` float64 matrix `values` (row by row), stored in
    /// Fortran (column) order, as numpy writes `np.asfortranarray(phi)`.
    fn fortran_npy(values: &[f64], rows: usize, columns: usize) -> Vec<u8> {
        let mut header =
            format!("{{'descr': '<f8', 'fortran_order': True, 'shape': ({rows}, {columns}), }}");
        while (10 + header.len() + 1) % 64 != 0 {
            header.push(' ');
        }
        header.push('\n');
        let mut bytes = b"\x93NUMPY\x01\x00".to_vec();
        bytes.extend_from_slice(&(header.len() as u16).to_le_bytes());
        bytes.extend_from_slice(header.as_bytes());
        for column in 0..columns {
            for row in 0..rows {
                bytes.extend_from_slice(&values[row * columns + column].to_le_bytes());
            }
        }
        bytes
    }

    #[test]
    fn a_feature_matrix_in_fortran_order_is_read_by_rows_and_columns() {
        let mdp = crate::gridworld::gridworld(4, 3, 0.9, 5).unwrap();
        let path = scratch("c-order.npz");
        write(&mdp, &path).unwrap();
        let fortran = scratch("fortran.npz");
        let mut out = without_phi(&path, &fortran);
        let (rows, k) = (mdp.n_states() * mdp.n_actions(), mdp.n_features());
        let phi: Vec<f64> = (0..mdp.n_states())
            .flat_map(|s| (0..mdp.n_actions()).map(move |a| (s, a)))
            .flat_map(|(s, a)| mdp.features(s, a).to_vec())
            .collect();
        out.start_file("phi.npy", stored()).unwrap();
        out.write_all(&fortran_npy(&phi, rows, k)).unwrap();
        out.finish().unwrap();
        assert_eq!(read(&fortran).unwrap().to_toml(), mdp.to_toml());
    }

    #[test]
    fn broken_archives_are_refused_with_the_array_named() {
        let path = scratch("broken.npz");
        std::fs::write(&path, b"not a zip").unwrap();
        let error = read(&path).unwrap_err().to_string();
        assert!(error.contains("not a NumPy .npz"), "{error}");
        let mdp = crate::gridworld::gridworld(3, 2, 0.9, 1).unwrap();
        write(&mdp, &path).unwrap();
        let other = scratch("no-phi.npz");
        without_phi(&path, &other).finish().unwrap();
        let error = read(&other).unwrap_err().to_string();
        assert!(error.contains("no array phi"), "{error}");
    }
}
