//! Parquet export of simulation output.
//!
//! * [`Table`] is an in-memory table of named, unit-carrying columns plus
//!   key-value metadata (scene name, time, step, ...).
//! * [`write_table`] writes a table as one snappy-compressed Parquet file,
//!   atomically (temporary file, fsync, rename), and [`read_table`] reads it
//!   back (it also reads files written by other tools, e.g. pyarrow, as long as
//!   the columns have one of the supported types).
//! * [`SeriesWriter`] accumulates a time series (one `f64` row per output
//!   instant) and makes it durable on every [`SeriesWriter::flush`].
//!
//! Each column's unit is stored in the Arrow field metadata under the key
//! [`UNIT_KEY`] (`"unit"`); the table metadata is stored both as Arrow schema
//! metadata and as Parquet file key-value metadata, so pyarrow shows it in
//! `pq.read_schema(path).metadata` and the field units in
//! `pq.read_schema(path).field(name).metadata`.

use std::collections::{HashMap, HashSet};
use std::fmt;
use std::fs::{self, File};
use std::path::{Path, PathBuf};
use std::sync::Arc;

use arrow_array::cast::AsArray;
use arrow_array::types::{Float64Type, UInt16Type, UInt32Type};
use arrow_array::{
    Array, ArrayRef, BooleanArray, Float64Array, RecordBatch, RecordBatchOptions, StringArray,
    UInt16Array, UInt32Array,
};
use arrow_schema::{ArrowError, DataType, Field, Schema};
use parquet::arrow::ArrowWriter;
use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;
use parquet::basic::Compression;
use parquet::errors::ParquetError;
use parquet::file::metadata::KeyValue;
use parquet::file::properties::WriterProperties;

/// Key of the Arrow field metadata entry that holds a column's unit.
pub const UNIT_KEY: &str = "unit";

/// Metadata key reserved by the Parquet Arrow writer for the serialized Arrow
/// schema; a [`Table`] may not use it.
const ARROW_SCHEMA_KEY: &str = "ARROW:schema";

/// The values of one column of a [`Table`].
#[derive(Debug, Clone, PartialEq)]
pub enum ColumnData {
    /// 64-bit floats, written as Arrow `Float64`.
    F64(Vec<f64>),
    /// Unsigned 32-bit integers, written as Arrow `UInt32`.
    U32(Vec<u32>),
    /// Unsigned 16-bit integers, written as Arrow `UInt16`.
    U16(Vec<u16>),
    /// Booleans, written as Arrow `Boolean`.
    Bool(Vec<bool>),
    /// Strings, written as Arrow `Utf8` (dictionary-encoded in the Parquet
    /// file where that pays off).
    Str(Vec<String>),
}

impl ColumnData {
    /// Number of values in the column.
    pub fn len(&self) -> usize {
        match self {
            ColumnData::F64(v) => v.len(),
            ColumnData::U32(v) => v.len(),
            ColumnData::U16(v) => v.len(),
            ColumnData::Bool(v) => v.len(),
            ColumnData::Str(v) => v.len(),
        }
    }

    /// Whether the column has no values.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The Arrow type this column is written as.
    pub fn data_type(&self) -> DataType {
        match self {
            ColumnData::F64(_) => DataType::Float64,
            ColumnData::U32(_) => DataType::UInt32,
            ColumnData::U16(_) => DataType::UInt16,
            ColumnData::Bool(_) => DataType::Boolean,
            ColumnData::Str(_) => DataType::Utf8,
        }
    }

    fn to_array(&self) -> ArrayRef {
        match self {
            ColumnData::F64(v) => Arc::new(Float64Array::from(v.clone())),
            ColumnData::U32(v) => Arc::new(UInt32Array::from(v.clone())),
            ColumnData::U16(v) => Arc::new(UInt16Array::from(v.clone())),
            ColumnData::Bool(v) => Arc::new(BooleanArray::from(v.clone())),
            ColumnData::Str(v) => Arc::new(StringArray::from_iter_values(v)),
        }
    }
}

/// One named column of a [`Table`], with its physical unit.
#[derive(Debug, Clone, PartialEq)]
pub struct Column {
    /// Column name; unique within a table.
    pub name: String,
    /// Physical unit, e.g. `"m"`, `"Pa"`, `"1"` for dimensionless; may be empty.
    pub unit: String,
    /// The values.
    pub data: ColumnData,
}

/// A table of equally long columns plus key-value metadata, the unit of
/// [`write_table`] and [`read_table`].
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Table {
    /// The columns, in file order.
    pub columns: Vec<Column>,
    /// Key-value metadata stored in the Parquet file (e.g. scene name, time,
    /// step). Keys must be unique and must not be `"ARROW:schema"`.
    pub metadata: Vec<(String, String)>,
}

impl Table {
    /// An empty table: no columns, no metadata.
    pub fn new() -> Self {
        Self::default()
    }

    /// Appends a column; chainable. Nothing is checked here, see
    /// [`Table::validate`].
    pub fn push(&mut self, name: &str, unit: &str, data: ColumnData) -> &mut Self {
        self.columns.push(Column {
            name: name.to_owned(),
            unit: unit.to_owned(),
            data,
        });
        self
    }

    /// Number of rows: the length of the first column, 0 without columns.
    pub fn rows(&self) -> usize {
        self.columns.first().map_or(0, |c| c.data.len())
    }

    /// Returns the column called `name`, if any.
    pub fn column(&self, name: &str) -> Option<&Column> {
        self.columns.iter().find(|c| c.name == name)
    }

    /// The values of the Float64 column called `name`; `None` if there is no such column or
    /// it holds another type.
    pub fn f64(&self, name: &str) -> Option<&[f64]> {
        match &self.column(name)?.data {
            ColumnData::F64(v) => Some(v),
            _ => None,
        }
    }

    /// Checks that all columns have the same length, column names are unique,
    /// and metadata keys are unique and not reserved.
    ///
    /// The error is [`ExportError::InvalidTable`] without a path.
    pub fn validate(&self) -> Result<(), ExportError> {
        self.check().map_err(|problem| ExportError::InvalidTable {
            path: None,
            problem,
        })
    }

    fn check(&self) -> Result<(), TableProblem> {
        let expected = self.rows();
        let mut names = HashSet::new();
        for column in &self.columns {
            if !names.insert(column.name.as_str()) {
                return Err(TableProblem::DuplicateColumn {
                    column: column.name.clone(),
                });
            }
            let found = column.data.len();
            if found != expected {
                return Err(TableProblem::LengthMismatch {
                    column: column.name.clone(),
                    found,
                    first_column: self.columns[0].name.clone(),
                    expected,
                });
            }
        }
        let mut keys = HashSet::new();
        for (key, _) in &self.metadata {
            if key == ARROW_SCHEMA_KEY {
                return Err(TableProblem::ReservedMetadataKey { key: key.clone() });
            }
            if !keys.insert(key.as_str()) {
                return Err(TableProblem::DuplicateMetadataKey { key: key.clone() });
            }
        }
        Ok(())
    }

    fn to_record_batch(&self) -> Result<RecordBatch, ArrowError> {
        let fields: Vec<Field> = self
            .columns
            .iter()
            .map(|c| {
                Field::new(&c.name, c.data.data_type(), false)
                    .with_metadata(HashMap::from([(UNIT_KEY.to_owned(), c.unit.clone())]))
            })
            .collect();
        let metadata: HashMap<String, String> = self.metadata.iter().cloned().collect();
        let schema = Schema::new_with_metadata(fields, metadata);
        let arrays = self.columns.iter().map(|c| c.data.to_array()).collect();
        let options = RecordBatchOptions::new().with_row_count(Some(self.rows()));
        RecordBatch::try_new_with_options(Arc::new(schema), arrays, &options)
    }
}

/// What is wrong with a [`Table`] (see [`Table::validate`]).
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum TableProblem {
    /// Column `column` has `found` rows, the first column has `expected`.
    LengthMismatch {
        /// The offending column.
        column: String,
        /// Its length.
        found: usize,
        /// Name of the first column, which sets the table length.
        first_column: String,
        /// Length of the first column.
        expected: usize,
    },
    /// Two columns are called `column`.
    DuplicateColumn {
        /// The repeated name.
        column: String,
    },
    /// Two metadata entries have the key `key`.
    DuplicateMetadataKey {
        /// The repeated key.
        key: String,
    },
    /// The metadata key `key` is reserved by the file format.
    ReservedMetadataKey {
        /// The reserved key.
        key: String,
    },
    /// A file needs at least one column.
    NoColumns,
}

impl fmt::Display for TableProblem {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            TableProblem::LengthMismatch {
                column,
                found,
                first_column,
                expected,
            } => write!(
                f,
                "column {column:?} has {found} rows but column {first_column:?} has {expected}"
            ),
            TableProblem::DuplicateColumn { column } => {
                write!(f, "duplicate column name {column:?}")
            }
            TableProblem::DuplicateMetadataKey { key } => {
                write!(f, "duplicate metadata key {key:?}")
            }
            TableProblem::ReservedMetadataKey { key } => {
                write!(f, "metadata key {key:?} is reserved")
            }
            TableProblem::NoColumns => write!(f, "table has no columns"),
        }
    }
}

/// Errors of the Parquet export. Every variant that concerns a file names it.
#[derive(thiserror::Error, Debug)]
pub enum ExportError {
    /// A file system operation failed.
    #[error("{}: {action}: {source}", .path.display())]
    Io {
        /// The Parquet file being written or read.
        path: PathBuf,
        /// What was being done, e.g. "create temporary file ...".
        action: String,
        /// The underlying error.
        #[source]
        source: std::io::Error,
    },
    /// The Parquet library failed to encode or decode the file.
    #[error("{}: parquet: {source}", .path.display())]
    Parquet {
        /// The Parquet file.
        path: PathBuf,
        /// The underlying error.
        #[source]
        source: ParquetError,
    },
    /// The Arrow library rejected the data.
    #[error("{}: arrow: {source}", .path.display())]
    Arrow {
        /// The Parquet file.
        path: PathBuf,
        /// The underlying error.
        #[source]
        source: ArrowError,
    },
    /// The table is inconsistent (see [`Table::validate`]); `path` is the file
    /// it was to be written to, if any.
    #[error("{}invalid table: {problem}", path_prefix(.path))]
    InvalidTable {
        /// The target file, `None` from [`Table::validate`].
        path: Option<PathBuf>,
        /// What is wrong.
        problem: TableProblem,
    },
    /// A file being read has a column that cannot be represented in a
    /// [`Table`] (unsupported type or null values).
    #[error("{}: column {column:?}: {reason}", .path.display())]
    UnsupportedColumn {
        /// The Parquet file.
        path: PathBuf,
        /// The column name.
        column: String,
        /// Why it is not supported.
        reason: String,
    },
    /// [`SeriesWriter::push_row`] got a row of the wrong length.
    #[error("{}: row has {found} values but the series has {expected} columns", .path.display())]
    RowLength {
        /// The series file.
        path: PathBuf,
        /// Number of columns of the series.
        expected: usize,
        /// Number of values in the row.
        found: usize,
    },
    /// [`SeriesWriter::add_column`] was called after rows were pushed.
    #[error("{}: cannot add column {column:?} after {rows} rows were pushed", .path.display())]
    ColumnAfterRows {
        /// The series file.
        path: PathBuf,
        /// The column that was to be added.
        column: String,
        /// Rows already pushed.
        rows: usize,
    },
}

fn path_prefix(path: &Option<PathBuf>) -> String {
    match path {
        Some(p) => format!("{}: ", p.display()),
        None => String::new(),
    }
}

fn io_err(path: &Path, action: impl Into<String>) -> impl FnOnce(std::io::Error) -> ExportError {
    let path = path.to_path_buf();
    let action = action.into();
    move |source| ExportError::Io {
        path,
        action,
        source,
    }
}

fn parquet_err(path: &Path) -> impl FnOnce(ParquetError) -> ExportError {
    let path = path.to_path_buf();
    move |source| ExportError::Parquet { path, source }
}

fn arrow_err(path: &Path) -> impl FnOnce(ArrowError) -> ExportError {
    let path = path.to_path_buf();
    move |source| ExportError::Arrow { path, source }
}

/// `<path>.tmp`, the temporary file [`write_table`] writes before renaming.
fn tmp_path(path: &Path) -> PathBuf {
    let mut s = path.as_os_str().to_owned();
    s.push(".tmp");
    PathBuf::from(s)
}

/// Writes `table` as one snappy-compressed Parquet file at `path`, atomically.
///
/// The file is written to `<path>.tmp`, synced to disk, renamed over `path`,
/// and the containing directory is synced, so a reader (or a run that is
/// killed) sees either the old file or the complete new one, never a partial
/// one. On error the temporary file is removed and `path` is untouched.
///
/// The table must pass [`Table::validate`] and have at least one column.
/// Columns are written as non-nullable Arrow `Float64`, `UInt32`, `UInt16`,
/// `Boolean` and `Utf8` fields with the unit under the field metadata key
/// [`UNIT_KEY`]; the table metadata becomes Arrow schema metadata and Parquet
/// key-value metadata (in the table's order).
pub fn write_table(path: &Path, table: &Table) -> Result<(), ExportError> {
    let invalid = |problem| ExportError::InvalidTable {
        path: Some(path.to_path_buf()),
        problem,
    };
    table.check().map_err(invalid)?;
    if table.columns.is_empty() {
        return Err(invalid(TableProblem::NoColumns));
    }
    let batch = table.to_record_batch().map_err(arrow_err(path))?;
    let kv = table
        .metadata
        .iter()
        .map(|(k, v)| KeyValue::new(k.clone(), v.clone()))
        .collect();
    let props = WriterProperties::builder()
        .set_compression(Compression::SNAPPY)
        .set_key_value_metadata(Some(kv))
        .build();

    let tmp = tmp_path(path);
    let file = File::create(&tmp).map_err(io_err(
        path,
        format!("cannot create temporary file {}", tmp.display()),
    ))?;
    let written = (|| {
        let mut writer =
            ArrowWriter::try_new(file, batch.schema(), Some(props)).map_err(parquet_err(path))?;
        writer.write(&batch).map_err(parquet_err(path))?;
        let file = writer.into_inner().map_err(parquet_err(path))?;
        file.sync_all().map_err(io_err(
            path,
            format!("cannot sync temporary file {}", tmp.display()),
        ))?;
        fs::rename(&tmp, path).map_err(io_err(
            path,
            format!("cannot rename temporary file {} into place", tmp.display()),
        ))
    })();
    if let Err(e) = written {
        let _ = fs::remove_file(&tmp);
        return Err(e);
    }
    sync_parent_dir(path)
}

/// Syncs the directory containing `path` so that a rename into it is durable.
fn sync_parent_dir(path: &Path) -> Result<(), ExportError> {
    #[cfg(unix)]
    {
        let dir = match path.parent() {
            Some(p) if !p.as_os_str().is_empty() => p,
            _ => Path::new("."),
        };
        File::open(dir).and_then(|d| d.sync_all()).map_err(io_err(
            path,
            format!("cannot sync directory {}", dir.display()),
        ))?;
    }
    #[cfg(not(unix))]
    let _ = path;
    Ok(())
}

/// Reads a Parquet file into a [`Table`].
///
/// Reads files from [`write_table`] losslessly, and files from other tools
/// (pyarrow, polars, ...) whose columns are Float64, UInt32, UInt16, Boolean
/// or strings (Utf8, LargeUtf8, Utf8View or dictionary-encoded strings) with
/// no null values; all row groups are concatenated. A missing `"unit"` field
/// metadata entry gives an empty unit. The metadata is the Parquet key-value
/// metadata in file order (without `"ARROW:schema"`), followed by any further
/// Arrow schema metadata sorted by key.
pub fn read_table(path: &Path) -> Result<Table, ExportError> {
    let file = File::open(path).map_err(io_err(path, "cannot open file"))?;
    let builder = ParquetRecordBatchReaderBuilder::try_new(file).map_err(parquet_err(path))?;

    let mut metadata: Vec<(String, String)> = Vec::new();
    let mut seen = HashSet::new();
    if let Some(kvs) = builder.metadata().file_metadata().key_value_metadata() {
        for kv in kvs {
            if kv.key == ARROW_SCHEMA_KEY {
                continue;
            }
            if let Some(value) = &kv.value
                && seen.insert(kv.key.clone())
            {
                metadata.push((kv.key.clone(), value.clone()));
            }
        }
    }
    let schema = builder.schema().clone();
    let mut extra: Vec<_> = schema
        .metadata()
        .iter()
        .filter(|(k, _)| !seen.contains(*k))
        .map(|(k, v)| (k.clone(), v.clone()))
        .collect();
    extra.sort();
    metadata.extend(extra);

    let mut columns = schema
        .fields()
        .iter()
        .map(|field| {
            let data =
                empty_column(field.data_type()).ok_or_else(|| ExportError::UnsupportedColumn {
                    path: path.to_path_buf(),
                    column: field.name().clone(),
                    reason: format!("unsupported type {}", field.data_type()),
                })?;
            Ok(Column {
                name: field.name().clone(),
                unit: field.metadata().get(UNIT_KEY).cloned().unwrap_or_default(),
                data,
            })
        })
        .collect::<Result<Vec<_>, ExportError>>()?;

    let reader = builder.build().map_err(parquet_err(path))?;
    for batch in reader {
        let batch = batch.map_err(arrow_err(path))?;
        for (column, array) in columns.iter_mut().zip(batch.columns()) {
            append_array(&mut column.data, array.as_ref()).map_err(|reason| {
                ExportError::UnsupportedColumn {
                    path: path.to_path_buf(),
                    column: column.name.clone(),
                    reason,
                }
            })?;
        }
    }
    Ok(Table { columns, metadata })
}

fn is_string_type(dt: &DataType) -> bool {
    matches!(
        dt,
        DataType::Utf8 | DataType::LargeUtf8 | DataType::Utf8View
    )
}

/// An empty column for Arrow type `dt`, `None` if unsupported.
fn empty_column(dt: &DataType) -> Option<ColumnData> {
    Some(match dt {
        DataType::Float64 => ColumnData::F64(Vec::new()),
        DataType::UInt32 => ColumnData::U32(Vec::new()),
        DataType::UInt16 => ColumnData::U16(Vec::new()),
        DataType::Boolean => ColumnData::Bool(Vec::new()),
        dt if is_string_type(dt) => ColumnData::Str(Vec::new()),
        DataType::Dictionary(_, values) if is_string_type(values) => ColumnData::Str(Vec::new()),
        _ => return None,
    })
}

/// Appends the values of `array` to `data`; the error is the reason.
fn append_array(data: &mut ColumnData, array: &dyn Array) -> Result<(), String> {
    let nulls = array.logical_null_count();
    if nulls > 0 {
        return Err(format!("{nulls} null values"));
    }
    match data {
        ColumnData::F64(v) => v.extend(array.as_primitive::<Float64Type>().values()),
        ColumnData::U32(v) => v.extend(array.as_primitive::<UInt32Type>().values()),
        ColumnData::U16(v) => v.extend(array.as_primitive::<UInt16Type>().values()),
        ColumnData::Bool(v) => v.extend(array.as_boolean().values().iter()),
        ColumnData::Str(v) => v.extend(strings(array)?),
    }
    Ok(())
}

/// The values of a (possibly dictionary-encoded) string array without nulls.
fn strings(array: &dyn Array) -> Result<Vec<String>, String> {
    Ok(match array.data_type() {
        DataType::Utf8 => array.as_string::<i32>().iter().map(own).collect(),
        DataType::LargeUtf8 => array.as_string::<i64>().iter().map(own).collect(),
        DataType::Utf8View => array.as_string_view().iter().map(own).collect(),
        DataType::Dictionary(_, _) => {
            let dict = array.as_any_dictionary();
            let values = strings(dict.values().as_ref())?;
            dict.normalized_keys()
                .into_iter()
                .map(|k| values.get(k).cloned().unwrap_or_default())
                .collect()
        }
        dt => return Err(format!("unsupported type {dt}")),
    })
}

fn own(s: Option<&str>) -> String {
    s.unwrap_or_default().to_owned()
}

/// A growing time series of `f64` columns, kept in memory and written to one
/// Parquet file.
///
/// Every [`flush`](SeriesWriter::flush) rewrites the whole file atomically with
/// [`write_table`], so the file at `path` is always a complete, valid Parquet
/// file with all rows up to the last flush, even if the process is killed.
/// [`create`](SeriesWriter::create) already writes a valid file with no rows.
/// Dropping the writer without [`finish`](SeriesWriter::finish) does not
/// flush: rows pushed after the last flush are lost, as in a killed run.
#[derive(Debug)]
pub struct SeriesWriter {
    path: PathBuf,
    table: Table,
    /// Rows pushed since the last successful write.
    dirty: bool,
}

impl SeriesWriter {
    /// Starts a series at `path` with the given `(name, unit)` columns, all
    /// `f64`, and file metadata; writes an empty (zero-row) file right away,
    /// which checks that `path` is writable.
    ///
    /// Fails on duplicate column names, duplicate or reserved metadata keys,
    /// no columns, or if the file cannot be written.
    pub fn create(
        path: &Path,
        columns: &[(&str, &str)],
        metadata: Vec<(String, String)>,
    ) -> Result<Self, ExportError> {
        Self::create_with_rows(path, columns, metadata, &[])
    }

    /// As [`create`](SeriesWriter::create), with `rows` already in the series (a run
    /// continued from a checkpoint): the first write holds them, so the file is never
    /// without them.
    pub fn create_with_rows(
        path: &Path,
        columns: &[(&str, &str)],
        metadata: Vec<(String, String)>,
        rows: &[Vec<f64>],
    ) -> Result<Self, ExportError> {
        let mut table = Table {
            columns: Vec::with_capacity(columns.len()),
            metadata,
        };
        for (name, unit) in columns {
            table.push(name, unit, ColumnData::F64(Vec::new()));
        }
        let mut writer = SeriesWriter {
            path: path.to_path_buf(),
            table,
            dirty: true,
        };
        for r in rows {
            writer.push_row(r)?;
        }
        writer.flush()?;
        Ok(writer)
    }

    /// Adds a column; only allowed before the first row is pushed. The file
    /// is rewritten with the new column on the next flush.
    pub fn add_column(&mut self, name: &str, unit: &str) -> Result<(), ExportError> {
        let rows = self.rows();
        if rows > 0 {
            return Err(ExportError::ColumnAfterRows {
                path: self.path.clone(),
                column: name.to_owned(),
                rows,
            });
        }
        if self.table.column(name).is_some() {
            return Err(ExportError::InvalidTable {
                path: Some(self.path.clone()),
                problem: TableProblem::DuplicateColumn {
                    column: name.to_owned(),
                },
            });
        }
        self.table.push(name, unit, ColumnData::F64(Vec::new()));
        self.dirty = true;
        Ok(())
    }

    /// Appends one row; `values` must have one value per column, in column
    /// order. The row is in memory only until the next flush.
    pub fn push_row(&mut self, values: &[f64]) -> Result<(), ExportError> {
        if values.len() != self.table.columns.len() {
            return Err(ExportError::RowLength {
                path: self.path.clone(),
                expected: self.table.columns.len(),
                found: values.len(),
            });
        }
        for (column, &value) in self.table.columns.iter_mut().zip(values) {
            match &mut column.data {
                ColumnData::F64(v) => v.push(value),
                _ => unreachable!("series columns are always f64"),
            }
        }
        self.dirty = true;
        Ok(())
    }

    /// Makes all rows pushed so far durable: atomically rewrites the file at
    /// `path` with every row (a no-op if nothing changed since the last
    /// flush). On error the previous file stays in place and the rows stay
    /// buffered, so a later flush can retry.
    pub fn flush(&mut self) -> Result<(), ExportError> {
        if self.dirty {
            write_table(&self.path, &self.table)?;
            self.dirty = false;
        }
        Ok(())
    }

    /// Flushes and closes the series; the file is then complete.
    pub fn finish(mut self) -> Result<(), ExportError> {
        self.flush()
    }

    /// Number of rows pushed so far (flushed or not).
    pub fn rows(&self) -> usize {
        self.table.rows()
    }

    /// The file the series is written to.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The series as a table (column names, units, metadata, all rows).
    pub fn table(&self) -> &Table {
        &self.table
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use arrow_array::{DictionaryArray, LargeStringArray, types::Int32Type};
    use parquet::arrow::ArrowWriter;

    fn sample_table() -> Table {
        let mut t = Table::new();
        t.push("x", "m", ColumnData::F64(vec![0.0, -1.5, f64::MAX, 1e-300]))
            .push("id", "1", ColumnData::U32(vec![0, 1, u32::MAX, 7]))
            .push("material", "1", ColumnData::U16(vec![3, 0, u16::MAX, 3]))
            .push(
                "fixed",
                "",
                ColumnData::Bool(vec![true, false, false, true]),
            )
            .push(
                "label",
                "1",
                ColumnData::Str(vec!["a".into(), "".into(), "üñí".into(), "a".into()]),
            );
        t.metadata = vec![
            ("scene".into(), "dam_break".into()),
            ("time".into(), "0.125".into()),
            ("step".into(), "42".into()),
        ];
        t
    }

    #[test]
    fn round_trip_all_types_metadata_units() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("t.parquet");
        let table = sample_table();
        table.validate().unwrap();
        assert_eq!(table.rows(), 4);
        write_table(&path, &table).unwrap();
        assert!(!tmp_path(&path).exists());
        let back = read_table(&path).unwrap();
        assert_eq!(back, table);

        // Also check the on-disk Arrow schema directly.
        let file = File::open(&path).unwrap();
        let builder = ParquetRecordBatchReaderBuilder::try_new(file).unwrap();
        let schema = builder.schema();
        let types: Vec<_> = schema
            .fields()
            .iter()
            .map(|f| f.data_type().clone())
            .collect();
        assert_eq!(
            types,
            [
                DataType::Float64,
                DataType::UInt32,
                DataType::UInt16,
                DataType::Boolean,
                DataType::Utf8
            ]
        );
        assert_eq!(schema.field(0).metadata()["unit"], "m");
        assert_eq!(schema.metadata()["scene"], "dam_break");
        let rg = builder.metadata().row_group(0);
        assert_eq!(rg.column(0).compression(), Compression::SNAPPY);
    }

    #[test]
    fn round_trip_empty_rows_and_overwrite() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("t.parquet");
        let mut empty = Table::new();
        empty
            .push("a", "s", ColumnData::F64(vec![]))
            .push("b", "", ColumnData::Str(vec![]));
        write_table(&path, &empty).unwrap();
        assert_eq!(read_table(&path).unwrap(), empty);
        // Overwriting an existing file works.
        let table = sample_table();
        write_table(&path, &table).unwrap();
        assert_eq!(read_table(&path).unwrap(), table);
    }

    #[test]
    fn unequal_lengths_is_error_naming_column() {
        let mut t = Table::new();
        t.push("a", "m", ColumnData::F64(vec![1.0, 2.0])).push(
            "short",
            "m",
            ColumnData::U32(vec![1]),
        );
        let err = t.validate().unwrap_err();
        let msg = err.to_string();
        assert!(msg.contains("\"short\""), "{msg}");
        assert!(matches!(
            err,
            ExportError::InvalidTable {
                problem: TableProblem::LengthMismatch { ref column, found: 1, expected: 2, .. },
                ..
            } if column == "short"
        ));

        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("bad.parquet");
        let err = write_table(&path, &t).unwrap_err();
        let msg = err.to_string();
        assert!(
            msg.contains("short") && msg.contains("bad.parquet"),
            "{msg}"
        );
        assert!(!path.exists());
        assert!(!tmp_path(&path).exists());
    }

    #[test]
    fn duplicate_names_is_error_naming_column() {
        let mut t = Table::new();
        t.push("p", "Pa", ColumnData::F64(vec![1.0]))
            .push("q", "1", ColumnData::F64(vec![1.0]))
            .push("p", "Pa", ColumnData::F64(vec![2.0]));
        let err = t.validate().unwrap_err();
        assert!(
            err.to_string().contains("duplicate column name \"p\""),
            "{err}"
        );

        let mut t = Table::new();
        t.push("p", "Pa", ColumnData::F64(vec![1.0]));
        t.metadata = vec![("k".into(), "1".into()), ("k".into(), "2".into())];
        assert!(t.validate().unwrap_err().to_string().contains("\"k\""));
        t.metadata = vec![(ARROW_SCHEMA_KEY.into(), "x".into())];
        assert!(t.validate().is_err());
    }

    #[test]
    fn no_columns_is_error() {
        let dir = tempfile::tempdir().unwrap();
        let err = write_table(&dir.path().join("e.parquet"), &Table::new()).unwrap_err();
        assert!(err.to_string().contains("no columns"), "{err}");
    }

    #[test]
    fn missing_directory_is_error_naming_path() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("does/not/exist/t.parquet");
        let err = write_table(&path, &sample_table()).unwrap_err();
        assert!(matches!(err, ExportError::Io { .. }), "{err:?}");
        assert!(
            err.to_string().contains(&path.display().to_string()),
            "{err}"
        );

        let err = SeriesWriter::create(&path, &[("t", "s")], vec![]).unwrap_err();
        assert!(
            err.to_string().contains(&path.display().to_string()),
            "{err}"
        );

        let err = read_table(&path).unwrap_err();
        assert!(
            err.to_string().contains(&path.display().to_string()),
            "{err}"
        );
    }

    #[test]
    fn read_garbage_is_error_naming_path() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("garbage.parquet");
        fs::write(&path, b"not a parquet file at all").unwrap();
        let err = read_table(&path).unwrap_err();
        assert!(matches!(err, ExportError::Parquet { .. }), "{err:?}");
        assert!(err.to_string().contains("garbage.parquet"), "{err}");
    }

    fn f64_col(table: &Table, name: &str) -> Vec<f64> {
        table.f64(name).expect("a Float64 column").to_vec()
    }

    #[test]
    fn series_writer_flush_read_finish() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("series.parquet");
        let meta = vec![("scene".to_string(), "s1".to_string())];
        let mut w = SeriesWriter::create(&path, &[("t", "s"), ("e", "J")], meta.clone()).unwrap();
        // Readable (empty) right after create.
        let t0 = read_table(&path).unwrap();
        assert_eq!(t0.rows(), 0);
        assert_eq!(t0.columns.len(), 2);

        w.push_row(&[0.0, 10.0]).unwrap();
        w.push_row(&[0.1, 11.0]).unwrap();
        w.flush().unwrap();
        let t1 = read_table(&path).unwrap();
        assert_eq!(f64_col(&t1, "t"), [0.0, 0.1]);
        assert_eq!(f64_col(&t1, "e"), [10.0, 11.0]);
        assert_eq!(t1.column("e").unwrap().unit, "J");
        assert_eq!(t1.metadata, meta);

        for i in 2..1000 {
            w.push_row(&[i as f64 * 0.1, 10.0 + i as f64]).unwrap();
        }
        // Not yet flushed: the file still has the old rows.
        assert_eq!(read_table(&path).unwrap().rows(), 2);
        w.flush().unwrap();
        let t2 = read_table(&path).unwrap();
        assert_eq!(t2.rows(), 1000);
        assert_eq!(f64_col(&t2, "e")[999], 1009.0);

        w.push_row(&[100.0, -1.0]).unwrap();
        assert_eq!(w.rows(), 1001);
        w.finish().unwrap();
        let t3 = read_table(&path).unwrap();
        assert_eq!(t3.rows(), 1001);
        assert_eq!(f64_col(&t3, "t")[1000], 100.0);
        assert!(!tmp_path(&path).exists());
    }

    #[test]
    fn series_writer_killed_after_flush_leaves_readable_file() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("killed.parquet");
        let mut w = SeriesWriter::create(&path, &[("t", "s")], vec![]).unwrap();
        for i in 0..5 {
            w.push_row(&[i as f64]).unwrap();
        }
        w.flush().unwrap();
        w.push_row(&[99.0]).unwrap(); // never flushed
        drop(w); // simulated kill: no finish
        let t = read_table(&path).unwrap();
        assert_eq!(f64_col(&t, "t"), [0.0, 1.0, 2.0, 3.0, 4.0]);
    }

    #[test]
    fn series_writer_errors() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("s.parquet");
        let err = SeriesWriter::create(&path, &[("a", "m"), ("a", "m")], vec![]).unwrap_err();
        assert!(err.to_string().contains("\"a\""), "{err}");

        let mut w = SeriesWriter::create(&path, &[("a", "m")], vec![]).unwrap();
        w.add_column("b", "m/s").unwrap();
        assert!(w.add_column("a", "m").is_err());
        let err = w.push_row(&[1.0]).unwrap_err();
        assert!(matches!(
            err,
            ExportError::RowLength {
                expected: 2,
                found: 1,
                ..
            }
        ));
        assert!(err.to_string().contains("s.parquet"));
        w.push_row(&[1.0, 2.0]).unwrap();
        let err = w.add_column("c", "").unwrap_err();
        assert!(err.to_string().contains("\"c\""), "{err}");
        w.finish().unwrap();
        let t = read_table(&path).unwrap();
        assert_eq!(t.column("b").unwrap().unit, "m/s");
        assert_eq!(f64_col(&t, "b"), [2.0]);
    }

    /// A file as another tool might write it: nullable fields, LargeUtf8 and
    /// dictionary strings, several row groups, no units, and no embedded Arrow
    /// schema.
    #[test]
    fn reads_foreign_file() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("foreign.parquet");
        let schema = Arc::new(Schema::new(vec![
            Field::new("x", DataType::Float64, true),
            Field::new("n", DataType::UInt32, true),
            Field::new("s", DataType::LargeUtf8, true),
            Field::new(
                "d",
                DataType::Dictionary(Box::new(DataType::Int32), Box::new(DataType::Utf8)),
                true,
            ),
        ]));
        let batch = RecordBatch::try_new(
            schema.clone(),
            vec![
                Arc::new(Float64Array::from(vec![1.0, 2.0, 3.0])),
                Arc::new(UInt32Array::from(vec![1, 2, 3])),
                Arc::new(LargeStringArray::from(vec!["a", "b", "c"])),
                Arc::new(
                    ["u", "v", "u"]
                        .into_iter()
                        .collect::<DictionaryArray<Int32Type>>(),
                ),
            ],
        )
        .unwrap();
        let props = WriterProperties::builder()
            .set_max_row_group_row_count(Some(2))
            .set_key_value_metadata(Some(vec![KeyValue::new("k".into(), "v".to_string())]))
            .build();
        let options = parquet::arrow::arrow_writer::ArrowWriterOptions::new()
            .with_properties(props)
            .with_skip_arrow_metadata(true);
        let mut w =
            ArrowWriter::try_new_with_options(File::create(&path).unwrap(), schema, options)
                .unwrap();
        w.write(&batch).unwrap();
        w.write(&batch).unwrap();
        w.close().unwrap();

        let t = read_table(&path).unwrap();
        assert_eq!(t.rows(), 6);
        assert_eq!(t.metadata, [("k".to_string(), "v".to_string())]);
        assert_eq!(t.column("x").unwrap().unit, "");
        assert_eq!(f64_col(&t, "x"), [1.0, 2.0, 3.0, 1.0, 2.0, 3.0]);
        assert_eq!(
            t.column("n").unwrap().data,
            ColumnData::U32(vec![1, 2, 3, 1, 2, 3])
        );
        let strs = |v: &[&str]| ColumnData::Str(v.iter().map(|s| s.to_string()).collect());
        assert_eq!(
            t.column("s").unwrap().data,
            strs(&["a", "b", "c", "a", "b", "c"])
        );
        assert_eq!(
            t.column("d").unwrap().data,
            strs(&["u", "v", "u", "u", "v", "u"])
        );
    }

    #[test]
    fn nulls_and_unsupported_types_are_errors_naming_column() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("nulls.parquet");
        let schema = Arc::new(Schema::new(vec![Field::new("x", DataType::Float64, true)]));
        let batch = RecordBatch::try_new(
            schema.clone(),
            vec![Arc::new(Float64Array::from(vec![Some(1.0), None]))],
        )
        .unwrap();
        let mut w = ArrowWriter::try_new(File::create(&path).unwrap(), schema, None).unwrap();
        w.write(&batch).unwrap();
        w.close().unwrap();
        let err = read_table(&path).unwrap_err();
        assert!(
            err.to_string().contains("column \"x\": 1 null values"),
            "{err}"
        );

        let path = dir.path().join("i64.parquet");
        let schema = Arc::new(Schema::new(vec![Field::new("i", DataType::Int64, false)]));
        let batch = RecordBatch::try_new(
            schema.clone(),
            vec![Arc::new(arrow_array::Int64Array::from(vec![1]))],
        )
        .unwrap();
        let mut w = ArrowWriter::try_new(File::create(&path).unwrap(), schema, None).unwrap();
        w.write(&batch).unwrap();
        w.close().unwrap();
        let err = read_table(&path).unwrap_err();
        assert!(
            err.to_string()
                .contains("column \"i\": unsupported type Int64"),
            "{err}"
        );
    }

    /// Writes sample files for a manual check with pyarrow when
    /// `EXPORT_SAMPLE_DIR` is set; does nothing otherwise.
    #[test]
    fn write_sample_files_for_manual_check() {
        let Some(dir) = std::env::var_os("EXPORT_SAMPLE_DIR") else {
            return;
        };
        let dir = PathBuf::from(dir);
        write_table(&dir.join("sample_table.parquet"), &sample_table()).unwrap();
        let mut w = SeriesWriter::create(
            &dir.join("sample_series.parquet"),
            &[("t", "s"), ("energy", "J")],
            vec![("scene".into(), "demo".into())],
        )
        .unwrap();
        for i in 0..10 {
            w.push_row(&[i as f64 * 0.5, 100.0 - i as f64]).unwrap();
        }
        w.finish().unwrap();
    }
}
