//! Parquet tables: `trajectory.parquet` and `metrics.parquet` of a run recorded with
//! `--format parquet` (docs/architecture.md, "A run directory").
//!
//! Written with the parquet crate's low-level column writer (no arrow): one flat schema of
//! required INT32 / INT64 / DOUBLE columns, named and ordered as the CSV headers; Snappy
//! compression; dictionary encoding for the integer columns, plain for the floats. Rows are
//! buffered and written as a row group every [`ROW_GROUP_ROWS`] rows, a count of rows and
//! nothing else, so that the bytes of a file depend only on the rows written (`swarmseg sim`
//! and a lockstep `swarmseg run` write identical files). The footer is written by
//! [`TableWriter::finish`], or, best effort, when the writer is dropped (an error or a panic
//! that unwinds); a process killed outright leaves a file without footer, which no reader can
//! open.
//!
//! [`TableReader`] reads any flat table of numeric columns back (required or optional — a
//! null reads as NaN —, INT32, INT64, FLOAT or DOUBLE; Snappy or uncompressed), row group by
//! row group, so that the same readers accept a file that pandas rewrote (polars writes zstd
//! unless told `compression="snappy"`; that codec is not compiled in: docs/benchmarks.md).

use crate::WorldError;
use parquet::basic::{Compression, Encoding, Repetition, Type as PhysicalType};
use parquet::column::reader::{ColumnReader, ColumnReaderImpl};
use parquet::data_type::{DataType, DoubleType, FloatType, Int32Type, Int64Type};
use parquet::file::properties::{WriterProperties, WriterVersion};
use parquet::file::reader::{FileReader, RowGroupReader};
use parquet::file::serialized_reader::SerializedFileReader;
use parquet::file::writer::SerializedFileWriter;
use parquet::schema::types::{ColumnPath, Type};
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// Rows per row group. A row group is buffered whole before it is written (about 80 bytes a
/// trajectory row: 5 MB for this many).
pub const ROW_GROUP_ROWS: usize = 1 << 16;

/// The type of a column as written.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Kind {
    Int32,
    Int64,
    Double,
}

enum Buf {
    I32(Vec<i32>),
    I64(Vec<i64>),
    F64(Vec<f64>),
}

fn write_err(path: &Path) -> impl FnOnce(parquet::errors::ParquetError) -> WorldError + '_ {
    move |e| WorldError::Write {
        path: path.to_path_buf(),
        error: match e {
            parquet::errors::ParquetError::External(inner) => {
                match inner.downcast::<std::io::Error>() {
                    Ok(io) => *io,
                    Err(other) => std::io::Error::other(other),
                }
            }
            other => std::io::Error::other(other),
        },
    }
}

/// One parquet file being written, a row at a time.
pub struct TableWriter {
    path: PathBuf,
    writer: Option<SerializedFileWriter<BufWriter<File>>>,
    columns: Vec<Buf>,
    rows: usize,
}

impl TableWriter {
    /// Create `path` with the columns `columns` (name and type, in order); `message` names the
    /// schema.
    pub fn create<S: AsRef<str>>(
        path: &Path,
        message: &str,
        columns: &[(S, Kind)],
    ) -> Result<Self, WorldError> {
        let mut fields = Vec::with_capacity(columns.len());
        let mut props = WriterProperties::builder()
            .set_writer_version(WriterVersion::PARQUET_1_0)
            .set_compression(Compression::SNAPPY)
            .set_max_row_group_size(ROW_GROUP_ROWS);
        for (name, kind) in columns {
            let (name, kind) = (name.as_ref(), *kind);
            let physical = match kind {
                Kind::Int32 => PhysicalType::INT32,
                Kind::Int64 => PhysicalType::INT64,
                Kind::Double => PhysicalType::DOUBLE,
            };
            let t = Type::primitive_type_builder(name, physical)
                .with_repetition(Repetition::REQUIRED)
                .build()
                .map_err(write_err(path))?;
            fields.push(Arc::new(t));
            if kind == Kind::Double {
                // positions and rates have few repeated values: a dictionary would be built
                // and thrown away for every page
                let c = ColumnPath::from(name);
                props = props
                    .set_column_dictionary_enabled(c.clone(), false)
                    .set_column_encoding(c, Encoding::PLAIN);
            }
        }
        let schema = Type::group_type_builder(message)
            .with_fields(fields)
            .build()
            .map_err(write_err(path))?;
        let file = File::create(path).map_err(|error| WorldError::Write {
            path: path.to_path_buf(),
            error,
        })?;
        let writer = SerializedFileWriter::new(
            BufWriter::with_capacity(1 << 16, file),
            Arc::new(schema),
            Arc::new(props.build()),
        )
        .map_err(write_err(path))?;
        Ok(Self {
            path: path.to_path_buf(),
            writer: Some(writer),
            columns: columns
                .iter()
                .map(|(_, k)| match k {
                    Kind::Int32 => Buf::I32(Vec::new()),
                    Kind::Int64 => Buf::I64(Vec::new()),
                    Kind::Double => Buf::F64(Vec::new()),
                })
                .collect(),
            rows: 0,
        })
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Set column `col` of the current row (an [`Kind::Int32`] column).
    pub fn put_i32(&mut self, col: usize, v: i32) {
        match &mut self.columns[col] {
            Buf::I32(b) => b.push(v),
            _ => panic!("column {col} of {} is not INT32", self.path.display()),
        }
    }

    /// Set column `col` of the current row (an [`Kind::Int64`] column).
    pub fn put_i64(&mut self, col: usize, v: i64) {
        match &mut self.columns[col] {
            Buf::I64(b) => b.push(v),
            _ => panic!("column {col} of {} is not INT64", self.path.display()),
        }
    }

    /// Set column `col` of the current row (a [`Kind::Double`] column).
    pub fn put_f64(&mut self, col: usize, v: f64) {
        match &mut self.columns[col] {
            Buf::F64(b) => b.push(v),
            _ => panic!("column {col} of {} is not DOUBLE", self.path.display()),
        }
    }

    /// End the current row (every column must have been set once); writes a row group when
    /// [`ROW_GROUP_ROWS`] rows are buffered.
    pub fn end_row(&mut self) -> Result<(), WorldError> {
        self.rows += 1;
        debug_assert!(self.columns.iter().all(|c| match c {
            Buf::I32(b) => b.len() == self.rows,
            Buf::I64(b) => b.len() == self.rows,
            Buf::F64(b) => b.len() == self.rows,
        }));
        if self.rows >= ROW_GROUP_ROWS {
            self.write_row_group()?;
        }
        Ok(())
    }

    /// Write the buffered rows as a row group. After a failed write the file is given up (left
    /// without its footer): nothing more is written to it, on drop neither.
    fn write_row_group(&mut self) -> Result<(), WorldError> {
        let r = self.try_write_row_group();
        if r.is_err() {
            self.writer = None;
        }
        r
    }

    fn try_write_row_group(&mut self) -> Result<(), WorldError> {
        if self.rows == 0 {
            return Ok(());
        }
        let Some(w) = self.writer.as_mut() else {
            return Err(WorldError::Write {
                path: self.path.clone(),
                error: std::io::Error::other("an earlier write to this file failed"),
            });
        };
        let path = &self.path;
        let mut rg = w.next_row_group().map_err(write_err(path))?;
        for buf in &mut self.columns {
            let mut col = rg
                .next_column()
                .map_err(write_err(path))?
                .expect("one column writer per schema column");
            match buf {
                Buf::I32(b) => {
                    col.typed::<Int32Type>()
                        .write_batch(b, None, None)
                        .map_err(write_err(path))?;
                    b.clear();
                }
                Buf::I64(b) => {
                    col.typed::<Int64Type>()
                        .write_batch(b, None, None)
                        .map_err(write_err(path))?;
                    b.clear();
                }
                Buf::F64(b) => {
                    col.typed::<DoubleType>()
                        .write_batch(b, None, None)
                        .map_err(write_err(path))?;
                    b.clear();
                }
            }
            col.close().map_err(write_err(path))?;
        }
        rg.close().map_err(write_err(path))?;
        self.rows = 0;
        Ok(())
    }

    /// Write the buffered rows and the footer.
    pub fn finish(mut self) -> Result<(), WorldError> {
        self.close()
    }

    fn close(&mut self) -> Result<(), WorldError> {
        self.write_row_group()?;
        if let Some(w) = self.writer.take() {
            w.close().map_err(write_err(&self.path))?;
        }
        Ok(())
    }
}

impl Drop for TableWriter {
    /// A writer dropped without [`TableWriter::finish`] (an error, a panic) still leaves a
    /// readable file with the rows it had.
    fn drop(&mut self) {
        if self.writer.is_some() {
            let _ = self.close();
        }
    }
}

/// A parquet file that could not be read.
#[derive(Debug, Clone, PartialEq)]
pub struct ReadError {
    pub path: PathBuf,
    pub message: String,
}

impl std::fmt::Display for ReadError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}: {}", self.path.display(), self.message)
    }
}

impl std::error::Error for ReadError {}

/// One parquet file being read, column by column within a row group.
pub struct TableReader {
    path: PathBuf,
    reader: SerializedFileReader<File>,
    columns: Vec<String>,
}

impl TableReader {
    pub fn open(path: &Path) -> Result<Self, ReadError> {
        let err = |message: String| ReadError {
            path: path.to_path_buf(),
            message,
        };
        let file = File::open(path).map_err(|e| err(e.to_string()))?;
        let reader = SerializedFileReader::new(file).map_err(|e| {
            err(format!(
                "not a readable parquet file ({e}); a run killed before its end leaves its \
                 parquet files without their footer"
            ))
        })?;
        let schema = reader.metadata().file_metadata().schema_descr_ptr();
        let mut columns = Vec::with_capacity(schema.num_columns());
        for c in schema.columns() {
            if c.max_rep_level() > 0 || c.path().parts().len() != 1 {
                return Err(err(format!(
                    "column `{}` is nested or repeated: a run table is flat",
                    c.path().string()
                )));
            }
            columns.push(c.name().to_string());
        }
        Ok(Self {
            path: path.to_path_buf(),
            reader,
            columns,
        })
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The column names, in file order.
    pub fn columns(&self) -> &[String] {
        &self.columns
    }

    pub fn column(&self, name: &str) -> Option<usize> {
        self.columns.iter().position(|c| c == name)
    }

    /// Whether column `col` holds numbers (INT32, INT64, FLOAT or DOUBLE).
    pub fn is_numeric(&self, col: usize) -> bool {
        matches!(
            self.physical(col),
            PhysicalType::INT32 | PhysicalType::INT64 | PhysicalType::FLOAT | PhysicalType::DOUBLE
        )
    }

    fn physical(&self, col: usize) -> PhysicalType {
        self.reader
            .metadata()
            .file_metadata()
            .schema_descr()
            .column(col)
            .physical_type()
    }

    pub fn row_groups(&self) -> usize {
        self.reader.num_row_groups()
    }

    pub fn rows(&self) -> u64 {
        self.reader.metadata().file_metadata().num_rows().max(0) as u64
    }

    fn err(&self, message: impl Into<String>) -> ReadError {
        ReadError {
            path: self.path.clone(),
            message: message.into(),
        }
    }

    /// Column `col` of row group `rg` as f64 (integers converted, nulls NaN).
    pub fn read_f64(&self, rg: usize, col: usize) -> Result<Vec<f64>, ReadError> {
        let (g, n) = self.group(rg, col)?;
        let r = g
            .get_column_reader(col)
            .map_err(|e| self.err(e.to_string()))?;
        let name = &self.columns[col];
        Ok(match r {
            ColumnReader::DoubleColumnReader(r) => {
                self.read_typed::<DoubleType>(r, n, name, f64::NAN)?
            }
            ColumnReader::FloatColumnReader(r) => self
                .read_typed::<FloatType>(r, n, name, f32::NAN)?
                .into_iter()
                .map(f64::from)
                .collect(),
            ColumnReader::Int64ColumnReader(r) => self
                .read_nullable::<Int64Type>(r, n, name)?
                .into_iter()
                .map(|v| v.map_or(f64::NAN, |v| v as f64))
                .collect(),
            ColumnReader::Int32ColumnReader(r) => self
                .read_nullable::<Int32Type>(r, n, name)?
                .into_iter()
                .map(|v| v.map_or(f64::NAN, f64::from))
                .collect(),
            _ => {
                return Err(self.err(format!(
                    "column `{name}` is {}, not a number",
                    self.physical(col)
                )));
            }
        })
    }

    /// Column `col` of row group `rg` as integers: an INT32 or INT64 column without nulls
    /// (ticks, robot ids, groups).
    pub fn read_i64(&self, rg: usize, col: usize) -> Result<Vec<i64>, ReadError> {
        let (g, n) = self.group(rg, col)?;
        let r = g
            .get_column_reader(col)
            .map_err(|e| self.err(e.to_string()))?;
        let name = &self.columns[col];
        let values: Vec<Option<i64>> = match r {
            ColumnReader::Int64ColumnReader(r) => self.read_nullable::<Int64Type>(r, n, name)?,
            ColumnReader::Int32ColumnReader(r) => self
                .read_nullable::<Int32Type>(r, n, name)?
                .into_iter()
                .map(|v| v.map(i64::from))
                .collect(),
            _ => {
                return Err(self.err(format!(
                    "column `{name}` is {}, not an integer column",
                    self.physical(col)
                )));
            }
        };
        values
            .into_iter()
            .enumerate()
            .map(|(i, v)| {
                v.ok_or_else(|| {
                    self.err(format!(
                        "column `{name}`: row {} of row group {rg} is null",
                        i
                    ))
                })
            })
            .collect()
    }

    /// Row group `rg` and its rows, once column `col` is known to be in a codec this build
    /// reads.
    fn group(
        &self,
        rg: usize,
        col: usize,
    ) -> Result<(Box<dyn RowGroupReader + '_>, usize), ReadError> {
        let g = self
            .reader
            .get_row_group(rg)
            .map_err(|e| self.err(e.to_string()))?;
        let codec = g.metadata().column(col).compression();
        if !matches!(codec, Compression::UNCOMPRESSED | Compression::SNAPPY) {
            return Err(self.err(format!(
                "column `{}` is compressed with {codec}; swarmseg reads Snappy (what it \
                 writes, and pandas' default) or uncompressed parquet files: write it with \
                 compression=\"snappy\"",
                self.columns[col]
            )));
        }
        let n = g.metadata().num_rows().max(0) as usize;
        Ok((g, n))
    }

    /// The `n` values of a column chunk, nulls replaced by `null`.
    fn read_typed<T: DataType>(
        &self,
        r: ColumnReaderImpl<T>,
        n: usize,
        name: &str,
        null: T::T,
    ) -> Result<Vec<T::T>, ReadError>
    where
        T::T: Copy,
    {
        Ok(self
            .read_nullable::<T>(r, n, name)?
            .into_iter()
            .map(|v| v.unwrap_or(null))
            .collect())
    }

    fn read_nullable<T: DataType>(
        &self,
        mut r: ColumnReaderImpl<T>,
        n: usize,
        name: &str,
    ) -> Result<Vec<Option<T::T>>, ReadError>
    where
        T::T: Copy,
    {
        let mut values: Vec<T::T> = Vec::with_capacity(n);
        let mut defs: Vec<i16> = Vec::with_capacity(n);
        let mut records = 0;
        while records < n {
            let (got, _, _) = r
                .read_records(n - records, Some(&mut defs), None, &mut values)
                .map_err(|e| self.err(format!("column `{name}`: {e}")))?;
            if got == 0 {
                break;
            }
            records += got;
        }
        if records != n {
            return Err(self.err(format!(
                "column `{name}`: {records} values where the row group has {n} rows"
            )));
        }
        // a required column has no definition levels: every record is a value
        if values.len() == n {
            return Ok(values.into_iter().map(Some).collect());
        }
        let mut it = values.into_iter();
        let out: Vec<Option<T::T>> = defs
            .iter()
            .map(|&d| if d > 0 { it.next() } else { None })
            .collect();
        if out.len() != n {
            return Err(self.err(format!(
                "column `{name}`: {} definition levels where the row group has {n} rows",
                out.len()
            )));
        }
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A file in a fresh directory (removed with the guard returned beside it).
    fn tmp(name: &str) -> (tempfile::TempDir, PathBuf) {
        let d = tempfile::Builder::new()
            .prefix(&format!("swarmseg-columnar-{name}-"))
            .tempdir()
            .unwrap();
        let p = d.path().join("t.parquet");
        (d, p)
    }

    #[test]
    fn values_round_trip_exactly_across_row_groups() {
        let (_dir, p) = tmp("round");
        let mut w = TableWriter::create(
            &p,
            "t",
            &[("a", Kind::Int64), ("b", Kind::Int32), ("c", Kind::Double)],
        )
        .unwrap();
        let n = ROW_GROUP_ROWS + 7;
        let c = |i: usize| match i % 5 {
            0 => f64::NAN,
            1 => -0.0,
            2 => f64::INFINITY,
            _ => (i as f64).sqrt() * 1e-300,
        };
        for i in 0..n {
            w.put_i64(0, i as i64 - 3);
            w.put_i32(1, (i % 11) as i32);
            w.put_f64(2, c(i));
            w.end_row().unwrap();
        }
        w.finish().unwrap();
        let r = TableReader::open(&p).unwrap();
        assert_eq!(r.columns(), ["a", "b", "c"]);
        assert_eq!((r.row_groups(), r.rows()), (2, n as u64));
        let (mut a, mut b, mut cc) = (Vec::new(), Vec::new(), Vec::new());
        for g in 0..r.row_groups() {
            a.extend(r.read_i64(g, 0).unwrap());
            b.extend(r.read_i64(g, 1).unwrap());
            cc.extend(r.read_f64(g, 2).unwrap());
        }
        for i in 0..n {
            assert_eq!(a[i], i as i64 - 3);
            assert_eq!(b[i], (i % 11) as i64);
            assert_eq!(cc[i].to_bits(), c(i).to_bits(), "row {i}");
        }
        assert!(
            r.read_i64(0, 2)
                .unwrap_err()
                .message
                .contains("not an integer")
        );
    }

    #[test]
    fn a_dropped_writer_leaves_a_readable_file_and_a_truncated_one_is_refused() {
        let (_dir, p) = tmp("drop");
        {
            let mut w = TableWriter::create(&p, "t", &[("x", Kind::Double)]).unwrap();
            w.put_f64(0, 1.5);
            w.end_row().unwrap();
        }
        let r = TableReader::open(&p).unwrap();
        assert_eq!(r.read_f64(0, 0).unwrap(), [1.5]);
        let bytes = std::fs::read(&p).unwrap();
        std::fs::write(&p, &bytes[..bytes.len() / 2]).unwrap();
        let e = TableReader::open(&p).err().unwrap();
        assert!(e.message.contains("footer"), "{e}");
    }

    #[test]
    fn optional_columns_read_nulls_as_nan() {
        // as pandas writes them: OPTIONAL columns
        let (_dir, p) = tmp("optional");
        let schema = Type::group_type_builder("t")
            .with_fields(vec![Arc::new(
                Type::primitive_type_builder("x", PhysicalType::DOUBLE)
                    .with_repetition(Repetition::OPTIONAL)
                    .build()
                    .unwrap(),
            )])
            .build()
            .unwrap();
        let mut w = SerializedFileWriter::new(
            File::create(&p).unwrap(),
            Arc::new(schema),
            Arc::new(WriterProperties::builder().build()),
        )
        .unwrap();
        let mut rg = w.next_row_group().unwrap();
        let mut c = rg.next_column().unwrap().unwrap();
        c.typed::<DoubleType>()
            .write_batch(&[1.0, 3.0], Some(&[1, 0, 1]), None)
            .unwrap();
        c.close().unwrap();
        rg.close().unwrap();
        w.close().unwrap();
        let r = TableReader::open(&p).unwrap();
        let v = r.read_f64(0, 0).unwrap();
        assert_eq!((v.len(), v[0], v[2]), (3, 1.0, 3.0));
        assert!(v[1].is_nan());
    }
}
