//! The C interface of fivebar's inference path: open a trained model file (or
//! its bytes), ask what it expects, predict X(t), Y(t) for one trial of raw
//! samples with exactly the preprocessing of `fivebar predict`
//! ([`fivebar::infer`]), read the last error, free.
//!
//! The header is `include/fivebar.h`, kept by hand and documented item by
//! item; a test (`header_test.rs`) holds it to the functions, constants and
//! result codes defined here. Built as `libfivebar_capi.a` and
//! `libfivebar_capi.so` on the library without default features, so the C
//! library is the inference-only build by construction.
//!
//! Habits of rustls-ffi: every fallible function returns a [`fivebar_result`];
//! every body runs inside one boundary (`guard`), which turns a panic into
//! `FIVEBAR_PANIC`, so no unwinding crosses into C; null pointers are checked
//! first; the model is an opaque handle with a matching `_free`. The message of
//! the last failure is kept per thread ([`fivebar_last_error`], like `errno` or
//! libgit2's `git_error_last`) rather than per handle (SQLite's `errmsg`):
//! a handle may be shared by threads, and a per-handle message could be
//! overwritten by another thread between the failing call and its reading;
//! opening has no handle to keep it in yet.
//!
//! Thread safety: a handle holds its network and a B = 1 workspace behind a
//! mutex, so it may be used from several threads at once; calls on one handle
//! run one after another, calls on different handles in parallel.

#![deny(unsafe_op_in_unsafe_fn, missing_docs)]

use std::cell::RefCell;
use std::ffi::{c_char, c_int, CStr, CString};
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::{Path, PathBuf};
use std::sync::Mutex;

use fivebar::data::dataset::DatasetError;
use fivebar::data::features::FeatureSet;
use fivebar::data::resample::ResampleError;
use fivebar::infer::{InferError, Predictor, SAMPLE_COLUMNS};
use fivebar::nn::weights::WeightsError;
use fivebar::nn::Workspace;
use fivebar::rehome::{Calibration, Limits, Member, RehomeError, Verdict};

#[cfg(test)]
mod header_test;

/// What a call did: `FIVEBAR_OK` or why it failed (`fivebar_result_text`
/// names it, [`fivebar_last_error`] says what exactly).
#[allow(non_camel_case_types)]
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum fivebar_result {
    /// Success.
    FIVEBAR_OK = 0,
    /// A pointer argument that must not be NULL was NULL.
    FIVEBAR_NULL_PARAMETER = 1,
    /// The model file could not be read.
    FIVEBAR_IO_ERROR = 2,
    /// Not a fivebar model file, or a damaged or unsupported one.
    FIVEBAR_BAD_MODEL = 3,
    /// A length argument does not fit (samples, output steps).
    FIVEBAR_BAD_LENGTH = 4,
    /// A sample is NaN or infinite.
    FIVEBAR_NOT_FINITE = 5,
    /// The sample times do not increase strictly.
    FIVEBAR_BAD_TIME = 6,
    /// An input lies so far outside the training data that the network
    /// cannot represent it, or the prediction is not finite.
    FIVEBAR_OUT_OF_RANGE = 7,
    /// The buffers overlap each other or a pointer is misaligned for `double`.
    FIVEBAR_BAD_BUFFER = 8,
    /// A bug: a panic was caught at the boundary (or an earlier one left the
    /// handle unusable). The message says where; please report it.
    FIVEBAR_PANIC = 9,
    /// A re-home was answered, but its verdict is `unreliable`: the result is
    /// filled and the reasons are in the text (and the last error).
    FIVEBAR_UNRELIABLE = 10,
    /// The calibration file could not be read, is not one, or was made for
    /// other models.
    FIVEBAR_BAD_CALIBRATION = 11,
}

use fivebar_result::*;

/// The column count of one raw sample (`FIVEBAR_SAMPLE_COLUMNS` in the header).
pub const FIVEBAR_SAMPLE_COLUMNS: usize = SAMPLE_COLUMNS.len();

/// The 12 input channels by name, as C strings, in model-input order
/// ([`fivebar::data::features::CHANNELS`]; a test keeps them equal).
const CHANNEL_NAMES: [&CStr; 12] = [
    c"Fx",
    c"Fy",
    c"MA(Fx)",
    c"MA(Fy)",
    c"CUM(Fx)",
    c"CUM(Fy)",
    c"DIFF(Fx)",
    c"DIFF(Fy)",
    c"Enc1",
    c"Enc2",
    c"Enc1cum",
    c"Enc2cum",
];

/// `fivebar_version()`: the crate version, NUL-terminated.
const VERSION: &[u8] = concat!(env!("CARGO_PKG_VERSION"), "\0").as_bytes();

/// An opened model: the network with its preprocessing and normaliser, and a
/// workspace for one trial, behind a mutex (see the crate docs on threads).
/// C sees it only as `fivebar_model *`.
#[allow(non_camel_case_types)]
pub struct fivebar_model {
    /// Read without the lock: they never change.
    features: FeatureSet,
    steps: usize,
    inner: Mutex<Inner>,
}

struct Inner {
    predictor: Predictor,
    /// (B = 1, T) activations, reused by every prediction on this handle.
    ws: Workspace<f32>,
}

/// A failed call: its code and its message.
struct Failure {
    code: fivebar_result,
    message: String,
}

impl Failure {
    fn new(code: fivebar_result, message: impl Into<String>) -> Self {
        Failure {
            code,
            message: message.into(),
        }
    }

    fn null(argument: &str) -> Self {
        Failure::new(
            FIVEBAR_NULL_PARAMETER,
            format!("argument `{argument}` is NULL"),
        )
    }
}

impl From<InferError> for Failure {
    fn from(e: InferError) -> Self {
        Failure::new(infer_code(&e), fivebar::error_chain(&e))
    }
}

/// The result code of an inference error.
fn infer_code(e: &InferError) -> fivebar_result {
    match e {
        InferError::Weights(WeightsError::File(_)) => FIVEBAR_IO_ERROR,
        InferError::Weights(_)
        | InferError::MissingKey { .. }
        | InferError::BadKey { .. }
        | InferError::Format { .. }
        | InferError::Inputs { .. }
        | InferError::SeqLen { .. }
        | InferError::Workspace { .. }
        | InferError::Normalise(_) => FIVEBAR_BAD_MODEL,
        InferError::SampleShape { .. } | InferError::TooFewSamples { .. } => FIVEBAR_BAD_LENGTH,
        InferError::NotFinite { .. } => FIVEBAR_NOT_FINITE,
        InferError::TimeNotIncreasing { .. } => FIVEBAR_BAD_TIME,
        InferError::InputOutOfRange { .. } | InferError::NonFinitePrediction { .. } => {
            FIVEBAR_OUT_OF_RANGE
        }
        InferError::Dataset(d) => match d {
            DatasetError::Resample { source, .. } => match source {
                ResampleError::TooShort { .. } | ResampleError::LengthMismatch { .. } => {
                    FIVEBAR_BAD_LENGTH
                }
                ResampleError::NotIncreasing { .. } => FIVEBAR_BAD_TIME,
                ResampleError::NotFinite { .. } => FIVEBAR_NOT_FINITE,
                ResampleError::BadTarget { .. } => FIVEBAR_BAD_MODEL,
            },
            DatasetError::Empty => FIVEBAR_BAD_LENGTH,
            DatasetError::Normalise(_) => FIVEBAR_BAD_MODEL,
            // Training-only errors: prediction never raises them.
            DatasetError::BatchTooLarge { .. }
            | DatasetError::ZeroBatch
            | DatasetError::Unlabelled { .. } => FIVEBAR_PANIC,
        },
    }
}

thread_local! {
    /// The message of this thread's last failed call.
    static LAST_ERROR: RefCell<CString> = RefCell::new(CString::default());
}

fn set_last_error(message: &str) {
    // A message never holds NUL, but one from a file name could: drop it.
    let text = CString::new(message.replace('\0', "")).unwrap_or_default();
    // During thread teardown the slot may be gone; the code still says enough.
    let _ = LAST_ERROR.try_with(|e| *e.borrow_mut() = text);
}

fn panic_text(payload: &(dyn std::any::Any + Send)) -> &str {
    payload
        .downcast_ref::<&str>()
        .copied()
        .or_else(|| payload.downcast_ref::<String>().map(String::as_str))
        .unwrap_or("(no message)")
}

/// The boundary of every fallible function: runs `body`, keeps the message of
/// a failure for [`fivebar_last_error`], and turns a panic into
/// `FIVEBAR_PANIC` so it never unwinds into C.
fn guard(body: impl FnOnce() -> Result<(), Failure>) -> fivebar_result {
    match catch_unwind(AssertUnwindSafe(body)) {
        Ok(Ok(())) => FIVEBAR_OK,
        Ok(Err(f)) => {
            set_last_error(&f.message);
            f.code
        }
        Err(payload) => {
            set_last_error(&format!(
                "internal error (a panic, please report it): {}",
                panic_text(payload.as_ref())
            ));
            FIVEBAR_PANIC
        }
    }
}

/// [`guard`] for functions that answer a value and have no code to return:
/// `fallback` on a panic.
fn guard_value<T>(fallback: T, body: impl FnOnce() -> T) -> T {
    catch_unwind(AssertUnwindSafe(body)).unwrap_or(fallback)
}

/// Checks the output pointer of an open call and sets `*model_out` to NULL, so
/// that a failure leaves no stale handle behind.
///
/// # Safety
/// `model_out` is NULL or points to writable storage for one pointer.
unsafe fn clear_model_out(model_out: *mut *mut fivebar_model) -> Result<(), Failure> {
    if model_out.is_null() {
        return Err(Failure::null("model_out"));
    }
    // SAFETY: non-NULL, checked above; the C caller owns the storage.
    unsafe { *model_out = std::ptr::null_mut() };
    Ok(())
}

/// The body of the `fivebar_model_open*` calls: clears `*model_out`, then
/// stores there the model `load` gives (a failure leaves it NULL).
///
/// # Safety
/// `model_out` is NULL or points to writable storage for one pointer.
unsafe fn open_into(
    model_out: *mut *mut fivebar_model,
    load: impl FnOnce() -> Result<Predictor, Failure>,
) -> fivebar_result {
    guard(|| {
        // SAFETY: the caller's contract.
        unsafe { clear_model_out(model_out) }?;
        publish(load()?, model_out);
        Ok(())
    })
}

/// Opens `predictor` as a handle and stores it in `*model_out`.
fn publish(predictor: Predictor, model_out: *mut *mut fivebar_model) {
    let ws = predictor.workspace(1);
    let handle = Box::new(fivebar_model {
        features: predictor.features(),
        steps: predictor.seq_len(),
        inner: Mutex::new(Inner { predictor, ws }),
    });
    // SAFETY: `model_out` was checked non-NULL by the caller and points to a
    // `fivebar_model *` the C caller owns; we write it and keep no reference.
    unsafe { *model_out = Box::into_raw(handle) };
}

/// Opens the model file at `path` (NUL-terminated, the platform's encoding);
/// see `fivebar.h`.
///
/// # Safety
/// `path` is NULL or a NUL-terminated string; `model_out` is NULL or points to
/// writable storage for one pointer.
#[no_mangle]
pub unsafe extern "C" fn fivebar_model_open(
    path: *const c_char,
    model_out: *mut *mut fivebar_model,
) -> fivebar_result {
    let load = || {
        if path.is_null() {
            return Err(Failure::null("path"));
        }
        // SAFETY: `path` is non-NULL and NUL-terminated (the contract); we only
        // read it, before returning, and C does not write it meanwhile.
        let bytes = unsafe { CStr::from_ptr(path) }.to_bytes();
        let path = path_from_bytes(bytes)?;
        Ok(Predictor::load(&path)?)
    };
    // SAFETY: `model_out` is NULL or writable storage for one pointer (the
    // function's contract).
    unsafe { open_into(model_out, load) }
}

#[cfg(unix)]
fn path_from_bytes(bytes: &[u8]) -> Result<PathBuf, Failure> {
    use std::os::unix::ffi::OsStrExt;
    Ok(Path::new(std::ffi::OsStr::from_bytes(bytes)).to_path_buf())
}

#[cfg(not(unix))]
fn path_from_bytes(bytes: &[u8]) -> Result<PathBuf, Failure> {
    std::str::from_utf8(bytes)
        .map(PathBuf::from)
        .map_err(|_| Failure::new(FIVEBAR_IO_ERROR, "the model path is not UTF-8"))
}

/// Opens a model file held in memory (`len` bytes at `bytes`, copied);
/// see `fivebar.h`.
///
/// # Safety
/// `bytes` is NULL or points to `len` readable bytes; `model_out` is NULL or
/// points to writable storage for one pointer.
#[no_mangle]
pub unsafe extern "C" fn fivebar_model_open_bytes(
    bytes: *const u8,
    len: usize,
    model_out: *mut *mut fivebar_model,
) -> fivebar_result {
    let load = || {
        if bytes.is_null() {
            return Err(Failure::null("bytes"));
        }
        if len > isize::MAX as usize {
            return Err(Failure::new(
                FIVEBAR_BAD_LENGTH,
                format!("len {len} is larger than any buffer"),
            ));
        }
        // SAFETY: `bytes` is non-NULL and points to `len` readable bytes (the
        // contract, len checked <= isize::MAX); u8 has no alignment. Shared
        // read only, while this call runs: the parser copies what it keeps.
        let data = unsafe { std::slice::from_raw_parts(bytes, len) };
        Ok(Predictor::from_bytes(data, Path::new("(model bytes)"))?)
    };
    // SAFETY: `model_out` is NULL or writable storage for one pointer (the
    // function's contract).
    unsafe { open_into(model_out, load) }
}

/// Frees a handle from `fivebar_model_open*`; NULL is a no-op.
///
/// # Safety
/// `model` is NULL or a handle not yet freed, which no other thread uses.
#[no_mangle]
pub unsafe extern "C" fn fivebar_model_free(model: *mut fivebar_model) {
    guard_value((), || {
        if !model.is_null() {
            // SAFETY: `model` came from `Box::into_raw` in `publish` and is
            // freed once (the contract); no other reference to it is live.
            drop(unsafe { Box::from_raw(model) });
        }
    })
}

/// The number of input channels C of the network (2, 4 or 12); 0 if `model`
/// is NULL.
///
/// # Safety
/// `model` is NULL or a live handle.
#[no_mangle]
pub unsafe extern "C" fn fivebar_model_input_count(model: *const fivebar_model) -> usize {
    guard_value(0, || {
        // SAFETY: NULL or a live handle (the contract); read-only field.
        unsafe { model.as_ref() }.map_or(0, |m| m.features.c_in())
    })
}

/// The name of input channel `index` ("Fx", ..., "Enc2cum"), a static string;
/// NULL if `model` is NULL or `index` is out of range.
///
/// # Safety
/// `model` is NULL or a live handle.
#[no_mangle]
pub unsafe extern "C" fn fivebar_model_input_name(
    model: *const fivebar_model,
    index: usize,
) -> *const c_char {
    guard_value(std::ptr::null(), || {
        // SAFETY: NULL or a live handle (the contract); read-only field.
        let Some(m) = (unsafe { model.as_ref() }) else {
            return std::ptr::null();
        };
        m.features
            .indices()
            .get(index)
            .map_or(std::ptr::null(), |&i| CHANNEL_NAMES[i].as_ptr())
    })
}

/// The number of steps T of every prediction (the model's sequence length);
/// 0 if `model` is NULL.
///
/// # Safety
/// `model` is NULL or a live handle.
#[no_mangle]
pub unsafe extern "C" fn fivebar_model_steps(model: *const fivebar_model) -> usize {
    guard_value(0, || {
        // SAFETY: NULL or a live handle (the contract); read-only field.
        unsafe { model.as_ref() }.map_or(0, |m| m.steps)
    })
}

impl fivebar_model {
    /// The handle's mutable state; a failure if an earlier call panicked
    /// while holding it.
    fn lock(&self) -> Result<std::sync::MutexGuard<'_, Inner>, Failure> {
        self.inner.lock().map_err(|_| {
            Failure::new(
                FIVEBAR_PANIC,
                "an earlier call on this model panicked; free it and open the model again",
            )
        })
    }
}

/// The number of doubles in `n_samples` rows, if a buffer of them can exist.
fn sample_values(n_samples: usize) -> Result<usize, Failure> {
    n_samples
        .checked_mul(FIVEBAR_SAMPLE_COLUMNS)
        .filter(|n| n.checked_mul(8).is_some_and(|b| b <= isize::MAX as usize))
        .ok_or_else(|| {
            Failure::new(
                FIVEBAR_BAD_LENGTH,
                format!("n_samples {n_samples} is larger than any buffer"),
            )
        })
}

/// The byte range a buffer of `len` doubles at `p` covers.
fn span(p: *const f64, len: usize) -> std::ops::Range<usize> {
    let a = p as usize;
    a..a.saturating_add(len.saturating_mul(std::mem::size_of::<f64>()))
}

fn overlap(a: &std::ops::Range<usize>, b: &std::ops::Range<usize>) -> bool {
    a.start < b.end && b.start < a.end
}

/// Predicts X(t), Y(t) of one trial; see `fivebar.h`.
///
/// # Safety
/// `model` is NULL or a live handle; `samples` is NULL or points to
/// `n_samples * FIVEBAR_SAMPLE_COLUMNS` readable doubles; `xy_mm` is NULL or
/// points to `2 * steps` writable doubles; `time_s` is NULL or points to
/// `steps` writable doubles. No other thread writes these buffers meanwhile.
#[no_mangle]
pub unsafe extern "C" fn fivebar_predict(
    model: *const fivebar_model,
    samples: *const f64,
    n_samples: usize,
    time_s: *mut f64,
    xy_mm: *mut f64,
    steps: usize,
) -> fivebar_result {
    guard(|| {
        // SAFETY: NULL or a live handle (the contract); shared access only
        // (the mutable state is behind the handle's mutex).
        let m = unsafe { model.as_ref() }.ok_or_else(|| Failure::null("model"))?;
        if samples.is_null() {
            return Err(Failure::null("samples"));
        }
        if xy_mm.is_null() {
            return Err(Failure::null("xy_mm"));
        }
        if steps != m.steps {
            return Err(Failure::new(
                FIVEBAR_BAD_LENGTH,
                format!(
                    "steps is {steps}, the model predicts {} (fivebar_model_steps)",
                    m.steps
                ),
            ));
        }
        let n_values = sample_values(n_samples)?;
        let align = std::mem::align_of::<f64>();
        let (s_in, s_xy) = (span(samples, n_values), span(xy_mm, 2 * steps));
        let s_t = (!time_s.is_null()).then(|| span(time_s, steps));
        let misaligned = [Some(&s_in), Some(&s_xy), s_t.as_ref()]
            .into_iter()
            .flatten()
            .any(|r| r.start % align != 0);
        let overlapping = overlap(&s_in, &s_xy)
            || s_t
                .as_ref()
                .is_some_and(|t| overlap(t, &s_in) || overlap(t, &s_xy));
        if misaligned || overlapping {
            return Err(Failure::new(
                FIVEBAR_BAD_BUFFER,
                if misaligned {
                    "a buffer is not aligned for double"
                } else {
                    "the output buffers overlap each other or the samples"
                },
            ));
        }
        // SAFETY: `samples` is non-NULL, aligned (checked) and points to
        // `n_values` readable doubles (the contract; the byte size was checked
        // <= isize::MAX). It overlaps neither output (checked), so this shared
        // slice aliases no `&mut` below.
        let input = unsafe { std::slice::from_raw_parts(samples, n_values) };
        let path = {
            let mut inner = m.lock()?;
            let Inner { predictor, ws } = &mut *inner;
            predictor.predict_samples(ws, input)?
        };
        // SAFETY: `xy_mm` is non-NULL, aligned (checked) and points to
        // `2 * steps` writable doubles (the contract); it overlaps neither the
        // samples nor `time_s` (checked), so this is the only live reference
        // to that memory.
        let xy = unsafe { std::slice::from_raw_parts_mut(xy_mm, 2 * steps) };
        xy.copy_from_slice(&path.xy);
        if !time_s.is_null() {
            // SAFETY: as for `xy_mm`, with `steps` doubles; disjoint from the
            // other two buffers (checked), and `xy` is no longer used.
            let t = unsafe { std::slice::from_raw_parts_mut(time_s, steps) };
            t.copy_from_slice(&path.time);
        }
        Ok(())
    })
}

/// Where one trial lies outside what the model was trained on, as text; see
/// `fivebar.h`.
///
/// # Safety
/// `model` is NULL or a live handle; `samples` is NULL or points to
/// `n_samples * FIVEBAR_SAMPLE_COLUMNS` readable doubles; `text` is NULL or
/// points to `capacity` writable bytes; `count` is NULL or points to a
/// writable `size_t`. No other thread writes these buffers meanwhile.
#[no_mangle]
pub unsafe extern "C" fn fivebar_check(
    model: *const fivebar_model,
    samples: *const f64,
    n_samples: usize,
    text: *mut c_char,
    capacity: usize,
    count: *mut usize,
) -> fivebar_result {
    guard(|| {
        // SAFETY: NULL or a live handle (the contract); shared access only.
        let m = unsafe { model.as_ref() }.ok_or_else(|| Failure::null("model"))?;
        if samples.is_null() {
            return Err(Failure::null("samples"));
        }
        if count.is_null() {
            return Err(Failure::null("count"));
        }
        if text.is_null() && capacity > 0 {
            return Err(Failure::null("text"));
        }
        let n_values = sample_values(n_samples)?;
        if !samples.is_aligned() {
            return Err(Failure::new(
                FIVEBAR_BAD_BUFFER,
                "a buffer is not aligned for double",
            ));
        }
        // SAFETY: non-NULL, aligned (checked), `n_values` readable doubles
        // (the contract; the byte size was checked <= isize::MAX).
        let input = unsafe { std::slice::from_raw_parts(samples, n_values) };
        let trial = fivebar::infer::trial_from_samples(input)?;
        let warnings = {
            let inner = m.lock()?;
            inner.predictor.timing_warnings(&trial)
        };
        // SAFETY: the contract of `text`, `capacity` and `count` (checked
        // non-NULL where needed above).
        unsafe { write_lines(&warnings, text, capacity, count) };
        Ok(())
    })
}

impl From<RehomeError> for Failure {
    fn from(e: RehomeError) -> Self {
        let code = match &e {
            RehomeError::NoModels | RehomeError::NoTrials | RehomeError::NoEncoders { .. } => {
                FIVEBAR_BAD_LENGTH
            }
            RehomeError::Infer { source, .. } => infer_code(source),
            RehomeError::Model { .. } => FIVEBAR_BAD_MODEL,
            RehomeError::NonFinite { .. } => FIVEBAR_OUT_OF_RANGE,
            RehomeError::Calibration { .. } => FIVEBAR_BAD_CALIBRATION,
        };
        Failure::new(code, fivebar::error_chain(&e))
    }
}

/// The models of a re-home and their calibration; C sees it only as
/// `fivebar_rehomer *`. Behind a mutex like a model handle.
#[allow(non_camel_case_types)]
pub struct fivebar_rehomer {
    inner: Mutex<RehomerInner>,
}

struct RehomerInner {
    members: Vec<Member>,
    /// The calibration and its file's name.
    calibration: Option<(Calibration, String)>,
}

/// The answer of `fivebar_rehome` (see `fivebar.h`).
#[allow(non_camel_case_types)]
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct fivebar_rehome_result {
    /// Absolute start x, y, mm.
    pub start_mm: [f64; 2],
    /// theta1, theta4 at t = 0, rad.
    pub theta_rad: [f64; 2],
    /// Offsets to add to the first trial's enc1, enc2, rad.
    pub encoder_offsets_rad: [f64; 2],
    /// The 95 % region: start +- these per axis, mm (NaN without calibration).
    pub half_width_mm: [f64; 2],
    /// Semi-axes x, y of the start's 95 % ellipse, mm (NaN without).
    pub ellipse_mm: [f64; 2],
    /// The per-axis region mapped to theta1, theta4, rad (NaN without).
    pub theta_half_width_rad: [f64; 2],
    /// The models' disagreement, mm.
    pub disagreement_mm: [f64; 2],
    /// Models and trials pooled.
    pub models: usize,
    /// Trials pooled.
    pub trials: usize,
}

/// Opens a re-homer: `n_models` model files and an optional calibration; see
/// `fivebar.h`.
///
/// # Safety
/// `model_paths` is NULL or points to `n_models` pointers, each NULL or a
/// NUL-terminated string; `calibration_path` is NULL or a NUL-terminated
/// string; `rehomer_out` is NULL or points to writable storage for one pointer.
#[no_mangle]
pub unsafe extern "C" fn fivebar_rehomer_open(
    model_paths: *const *const c_char,
    n_models: usize,
    calibration_path: *const c_char,
    rehomer_out: *mut *mut fivebar_rehomer,
) -> fivebar_result {
    guard(|| {
        if rehomer_out.is_null() {
            return Err(Failure::null("rehomer_out"));
        }
        // SAFETY: non-NULL (checked); the C caller owns the storage.
        unsafe { *rehomer_out = std::ptr::null_mut() };
        if model_paths.is_null() {
            return Err(Failure::null("model_paths"));
        }
        if n_models == 0 || n_models > 1 << 16 {
            return Err(Failure::new(
                FIVEBAR_BAD_LENGTH,
                format!("n_models is {n_models}: 1 to 65536 models are needed"),
            ));
        }
        // SAFETY: non-NULL (checked), `n_models` readable pointers (the
        // contract); pointers need no more than pointer alignment, which a C
        // array of them has.
        let paths = unsafe { std::slice::from_raw_parts(model_paths, n_models) };
        let mut members = Vec::with_capacity(n_models);
        for (i, &p) in paths.iter().enumerate() {
            if p.is_null() {
                return Err(Failure::null(&format!("model_paths[{i}]")));
            }
            // SAFETY: non-NULL and NUL-terminated (the contract); read now.
            let path = path_from_bytes(unsafe { CStr::from_ptr(p) }.to_bytes())?;
            members.push(Member::load(&path)?);
        }
        let calibration = if calibration_path.is_null() {
            None
        } else {
            // SAFETY: non-NULL and NUL-terminated (the contract); read now.
            let path = path_from_bytes(unsafe { CStr::from_ptr(calibration_path) }.to_bytes())?;
            let name = path.display().to_string();
            let c = Calibration::load(&path)?;
            c.check_members(&members, &name)?;
            c.fill_records(&mut members);
            Some((c, name))
        };
        let handle = Box::new(fivebar_rehomer {
            inner: Mutex::new(RehomerInner {
                members,
                calibration,
            }),
        });
        // SAFETY: checked non-NULL above; we write it and keep no reference.
        unsafe { *rehomer_out = Box::into_raw(handle) };
        Ok(())
    })
}

/// Frees a handle from `fivebar_rehomer_open`; NULL is a no-op.
///
/// # Safety
/// `rehomer` is NULL or a handle not yet freed, which no other thread uses.
#[no_mangle]
pub unsafe extern "C" fn fivebar_rehomer_free(rehomer: *mut fivebar_rehomer) {
    guard_value((), || {
        if !rehomer.is_null() {
            // SAFETY: from `Box::into_raw` in `fivebar_rehomer_open`, freed
            // once (the contract).
            drop(unsafe { Box::from_raw(rehomer) });
        }
    })
}

/// Writes `lines` joined by "; " into `text` (NUL-terminated, cut at
/// `capacity - 1` bytes on a character boundary) and their number into
/// `count`.
///
/// # Safety
/// `text` is NULL only if `capacity` is 0, else points to `capacity` writable
/// bytes; `count` is non-NULL and writable.
unsafe fn write_lines(lines: &[String], text: *mut c_char, capacity: usize, count: *mut usize) {
    if capacity > 0 {
        let joined = lines.join("; ");
        let mut end = joined.len().min(capacity - 1);
        while !joined.is_char_boundary(end) {
            end -= 1;
        }
        // SAFETY: `text` is non-NULL and points to `capacity` writable bytes
        // (the contract); `end + 1 <= capacity`.
        let out = unsafe { std::slice::from_raw_parts_mut(text.cast::<u8>(), end + 1) };
        out[..end].copy_from_slice(&joined.as_bytes()[..end]);
        out[end] = 0;
    }
    // SAFETY: non-NULL and writable (the contract).
    unsafe { count.write(lines.len()) };
}

/// Re-homes from `n_trials` trials at one unknown start; see `fivebar.h`.
///
/// # Safety
/// `rehomer` is NULL or a live handle; `samples` is NULL or points to
/// `n_trials` pointers, the i-th NULL or pointing to `n_samples[i] *
/// FIVEBAR_SAMPLE_COLUMNS` readable doubles; `n_samples` is NULL or points to
/// `n_trials` readable `size_t`; `result` is NULL or writable; `text` is NULL
/// or points to `capacity` writable bytes; `count` is NULL or writable. No
/// other thread writes these buffers meanwhile.
#[no_mangle]
pub unsafe extern "C" fn fivebar_rehome(
    rehomer: *const fivebar_rehomer,
    samples: *const *const f64,
    n_samples: *const usize,
    n_trials: usize,
    max_region_mm: f64,
    result: *mut fivebar_rehome_result,
    text: *mut c_char,
    capacity: usize,
    count: *mut usize,
) -> fivebar_result {
    guard(|| {
        // SAFETY: NULL or a live handle (the contract); shared access only.
        let r = unsafe { rehomer.as_ref() }.ok_or_else(|| Failure::null("rehomer"))?;
        for (p, name) in [
            (samples.is_null(), "samples"),
            (n_samples.is_null(), "n_samples"),
            (result.is_null(), "result"),
            (count.is_null(), "count"),
            (text.is_null() && capacity > 0, "text"),
        ] {
            if p {
                return Err(Failure::null(name));
            }
        }
        if n_trials == 0 || n_trials > 1 << 16 {
            return Err(Failure::new(
                FIVEBAR_BAD_LENGTH,
                format!("n_trials is {n_trials}: 1 to 65536 trials are needed"),
            ));
        }
        if !(max_region_mm.is_finite() && max_region_mm > 0.0) {
            return Err(Failure::new(
                FIVEBAR_OUT_OF_RANGE,
                format!("max_region_mm is {max_region_mm}: a positive distance in mm is needed"),
            ));
        }
        if !n_samples.is_aligned() || !result.is_aligned() || !count.is_aligned() {
            return Err(Failure::new(FIVEBAR_BAD_BUFFER, "a pointer is misaligned"));
        }
        // SAFETY: non-NULL (checked), `n_trials` readable pointers and sizes
        // (the contract; aligned, checked for the sizes).
        let (ptrs, lens) = unsafe {
            (
                std::slice::from_raw_parts(samples, n_trials),
                std::slice::from_raw_parts(n_samples, n_trials),
            )
        };
        let mut trials = Vec::with_capacity(n_trials);
        for (i, (&p, &n)) in ptrs.iter().zip(lens).enumerate() {
            if p.is_null() {
                return Err(Failure::null(&format!("samples[{i}]")));
            }
            if !p.is_aligned() {
                return Err(Failure::new(
                    FIVEBAR_BAD_BUFFER,
                    format!("samples[{i}] is not aligned for double"),
                ));
            }
            let values = sample_values(n)?;
            // SAFETY: non-NULL, aligned (checked), `values` readable doubles
            // (the contract; the byte size was checked <= isize::MAX).
            let input = unsafe { std::slice::from_raw_parts(p, values) };
            let trial = fivebar::infer::trial_from_samples(input).map_err(|e| {
                let f = Failure::from(e);
                Failure::new(f.code, format!("trial {i}: {}", f.message))
            })?;
            trials.push(trial);
        }
        let answer = {
            let mut inner = r.inner.lock().map_err(|_| {
                Failure::new(
                    FIVEBAR_PANIC,
                    "an earlier call on this re-homer panicked; free it and open it again",
                )
            })?;
            let RehomerInner {
                members,
                calibration,
            } = &mut *inner;
            fivebar::rehome::rehome(
                members,
                &trials,
                calibration.as_ref().map(|(c, n)| (c, n.as_str())),
                None,
                Limits { max_region_mm },
            )?
        };
        let nan = [f64::NAN; 2];
        let region = answer.region.as_ref();
        let out = fivebar_rehome_result {
            start_mm: answer.start_mm,
            theta_rad: answer.theta_rad,
            encoder_offsets_rad: answer.encoder_offsets_rad[0],
            half_width_mm: region.map_or(nan, |g| g.half_width_mm),
            ellipse_mm: region.map_or(nan, |g| g.ellipse_mm),
            theta_half_width_rad: region.map_or(nan, |g| g.theta_half_width_rad),
            disagreement_mm: answer.disagreement_mm,
            models: answer.models,
            trials: answer.trials,
        };
        // SAFETY: non-NULL, aligned (checked), writable (the contract).
        unsafe { result.write(out) };
        // SAFETY: the contract of `text`, `capacity` and `count` (checked
        // non-NULL where needed above).
        unsafe { write_lines(&answer.reasons, text, capacity, count) };
        match answer.verdict {
            Verdict::Ok => Ok(()),
            Verdict::Unreliable => Err(Failure::new(
                FIVEBAR_UNRELIABLE,
                format!("unreliable: {}", answer.reasons.join("; ")),
            )),
        }
    })
}

/// The message of this thread's last failed call (`""` before any), valid
/// until the next failed call on this thread; see `fivebar.h`.
#[no_mangle]
pub extern "C" fn fivebar_last_error() -> *const c_char {
    guard_value(c"".as_ptr(), || {
        // The pointer is into this thread's CString, which only a later
        // failure on this thread replaces.
        LAST_ERROR
            .try_with(|e| e.borrow().as_ptr())
            .unwrap_or(c"".as_ptr())
    })
}

/// A static description of a result code; unknown codes get
/// "unknown result code".
#[no_mangle]
pub extern "C" fn fivebar_result_text(code: c_int) -> *const c_char {
    guard_value(c"unknown result code".as_ptr(), || {
        result_text(code).unwrap_or(c"unknown result code").as_ptr()
    })
}

fn result_text(code: c_int) -> Option<&'static CStr> {
    let all = [
        (FIVEBAR_OK, c"success"),
        (FIVEBAR_NULL_PARAMETER, c"a pointer argument is NULL"),
        (FIVEBAR_IO_ERROR, c"the model file could not be read"),
        (
            FIVEBAR_BAD_MODEL,
            c"not a fivebar model file, or a damaged or unsupported one",
        ),
        (
            FIVEBAR_BAD_LENGTH,
            c"a length does not fit (samples or output steps)",
        ),
        (FIVEBAR_NOT_FINITE, c"a sample is NaN or infinite"),
        (
            FIVEBAR_BAD_TIME,
            c"the sample times do not increase strictly",
        ),
        (
            FIVEBAR_OUT_OF_RANGE,
            c"an input is too far outside the training data, or the prediction is not finite",
        ),
        (
            FIVEBAR_BAD_BUFFER,
            c"buffers overlap or a pointer is misaligned",
        ),
        (FIVEBAR_PANIC, c"internal error (a bug: please report it)"),
        (
            FIVEBAR_UNRELIABLE,
            c"the re-home was answered but its verdict is unreliable",
        ),
        (
            FIVEBAR_BAD_CALIBRATION,
            c"the calibration file could not be read or is not for these models",
        ),
    ];
    all.iter()
        .find(|(r, _)| *r as c_int == code)
        .map(|&(_, t)| t)
}

/// The library version ("0.1.0"), a static string.
#[no_mangle]
pub extern "C" fn fivebar_version() -> *const c_char {
    guard_value(c"".as_ptr(), || VERSION.as_ptr().cast())
}

#[cfg(test)]
mod tests {
    use super::*;

    const REFERENCE: &str = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../fixtures/reference-full/model_12.safetensors"
    );

    fn last_error() -> String {
        // SAFETY: fivebar_last_error returns a valid NUL-terminated string.
        unsafe { CStr::from_ptr(fivebar_last_error()) }
            .to_string_lossy()
            .into_owned()
    }

    fn open() -> *mut fivebar_model {
        let path = CString::new(REFERENCE).unwrap();
        let mut m = std::ptr::null_mut();
        // SAFETY: valid string and out pointer.
        let r = unsafe { fivebar_model_open(path.as_ptr(), &mut m) };
        assert_eq!(r, FIVEBAR_OK, "{}", last_error());
        assert!(!m.is_null());
        m
    }

    /// A trial that moves: 300 samples at 1 kHz.
    fn samples() -> Vec<f64> {
        (0..300)
            .flat_map(|i| {
                let t = i as f64 * 1e-3;
                [
                    t,
                    0.9,
                    -0.9,
                    2.0 * (t * 9.0).sin(),
                    -1.5 + t,
                    -2.2 + 0.3 * t * t,
                    -0.3 - 0.2 * t,
                ]
            })
            .collect()
    }

    #[test]
    fn handles_are_send_and_sync() {
        fn shared<T: Send + Sync>() {}
        shared::<fivebar_model>();
    }

    #[test]
    fn channel_names_are_the_library_s() {
        for (c, r) in CHANNEL_NAMES.iter().zip(fivebar::data::features::CHANNELS) {
            assert_eq!(c.to_str().unwrap(), r);
        }
    }

    #[test]
    fn the_reference_model_predicts_as_the_library_does() {
        let m = open();
        // SAFETY: live handle.
        let (c, t) = unsafe { (fivebar_model_input_count(m), fivebar_model_steps(m)) };
        assert_eq!((c, t), (12, 256));
        // SAFETY: live handle, in-range and out-of-range index.
        unsafe {
            let name = CStr::from_ptr(fivebar_model_input_name(m, 11));
            assert_eq!(name.to_str().unwrap(), "Enc2cum");
            assert!(fivebar_model_input_name(m, 12).is_null());
        }
        let s = samples();
        let (mut time, mut xy) = (vec![0.0; t], vec![0.0; 2 * t]);
        // SAFETY: buffers of the sizes passed.
        let r =
            unsafe { fivebar_predict(m, s.as_ptr(), 300, time.as_mut_ptr(), xy.as_mut_ptr(), t) };
        assert_eq!(r, FIVEBAR_OK, "{}", last_error());
        let mut p = Predictor::load(Path::new(REFERENCE)).unwrap();
        let mut ws = p.workspace(1);
        let want = p.predict_samples(&mut ws, &s).unwrap();
        assert_eq!(xy, want.xy);
        assert_eq!(time, want.time);
        assert!((time[255] - 0.299).abs() < 1e-12);
        // SAFETY: handle from open, freed once.
        unsafe { fivebar_model_free(m) };
    }

    #[test]
    fn bad_arguments_give_codes_and_messages_and_leave_outputs_alone() {
        let m = open();
        let mut s = samples();
        let (mut time, mut xy) = (vec![7.0; 256], vec![7.0; 512]);
        let call = |s: &[f64], n: usize, time: &mut [f64], xy: *mut f64, steps: usize| {
            // SAFETY: the buffers are at least as long as claimed.
            unsafe { fivebar_predict(m, s.as_ptr(), n, time.as_mut_ptr(), xy, steps) }
        };
        assert_eq!(
            call(&s, 300, &mut time, xy.as_mut_ptr(), 255),
            FIVEBAR_BAD_LENGTH
        );
        assert!(last_error().contains("steps is 255, the model predicts 256"));
        assert_eq!(
            call(&s, 1, &mut time, xy.as_mut_ptr(), 256),
            FIVEBAR_BAD_LENGTH
        );
        assert!(last_error().contains("at least 2 samples, got 1"));
        assert_eq!(
            call(&s, usize::MAX / 3, &mut time, xy.as_mut_ptr(), 256),
            FIVEBAR_BAD_LENGTH
        );
        s[17 * 7 + 4] = f64::NAN;
        assert_eq!(
            call(&s, 300, &mut time, xy.as_mut_ptr(), 256),
            FIVEBAR_NOT_FINITE
        );
        assert!(
            last_error().contains("sample 17, column `Fy`"),
            "{}",
            last_error()
        );
        s[17 * 7 + 4] = 0.0;
        s[40 * 7] = 0.0;
        assert_eq!(
            call(&s, 300, &mut time, xy.as_mut_ptr(), 256),
            FIVEBAR_BAD_TIME
        );
        assert!(last_error().contains("sample 40"), "{}", last_error());
        let s = samples();
        // xy_mm inside the samples.
        let mut both = s.clone();
        both.extend(vec![0.0; 512]);
        let inside = both[5..].as_mut_ptr();
        // SAFETY: `inside` points into `both`, long enough for 512 doubles.
        let r = unsafe { fivebar_predict(m, both.as_ptr(), 300, time.as_mut_ptr(), inside, 256) };
        assert_eq!(r, FIVEBAR_BAD_BUFFER);
        assert!(last_error().contains("overlap"));
        assert!(
            time.iter().chain(&xy).all(|&v| v == 7.0),
            "outputs were written"
        );
        let (sp, tp, xp) = (s.as_ptr(), time.as_mut_ptr(), xy.as_mut_ptr());
        // SAFETY: NULLs are what is tested; the rest is valid.
        unsafe {
            let predict = |model: *const fivebar_model, samples, time_s, xy_mm| {
                fivebar_predict(model, samples, 300, time_s, xy_mm, 256)
            };
            assert_eq!(
                predict(std::ptr::null(), sp, tp, xp),
                FIVEBAR_NULL_PARAMETER
            );
            assert!(last_error().contains("`model` is NULL"));
            assert_eq!(predict(m, std::ptr::null(), tp, xp), FIVEBAR_NULL_PARAMETER);
            assert_eq!(
                predict(m, sp, tp, std::ptr::null_mut()),
                FIVEBAR_NULL_PARAMETER
            );
            assert_eq!(
                predict(m, sp, std::ptr::null_mut(), xp),
                FIVEBAR_OK,
                "time_s is optional"
            );
            assert_eq!(fivebar_model_input_count(std::ptr::null()), 0);
            assert_eq!(fivebar_model_steps(std::ptr::null()), 0);
            assert!(fivebar_model_input_name(std::ptr::null(), 0).is_null());
            fivebar_model_free(std::ptr::null_mut());
            fivebar_model_free(m);
        }
    }

    #[test]
    fn bad_model_files_give_codes_and_name_the_file() {
        let mut m = std::ptr::null_mut();
        let missing = CString::new("/nonexistent/model.safetensors").unwrap();
        // SAFETY: valid string and out pointer.
        unsafe {
            assert_eq!(
                fivebar_model_open(missing.as_ptr(), &mut m),
                FIVEBAR_IO_ERROR
            );
            assert!(m.is_null());
            assert!(last_error().contains("/nonexistent/model.safetensors"));
            assert_eq!(
                fivebar_model_open(std::ptr::null(), &mut m),
                FIVEBAR_NULL_PARAMETER
            );
            assert_eq!(
                fivebar_model_open(missing.as_ptr(), std::ptr::null_mut()),
                FIVEBAR_NULL_PARAMETER
            );
        }
        let bytes = std::fs::read(REFERENCE).unwrap();
        for (cut, code) in [
            (bytes.len(), FIVEBAR_OK),
            (bytes.len() - 9, FIVEBAR_BAD_MODEL),
            (3, FIVEBAR_BAD_MODEL),
        ] {
            // SAFETY: `cut` <= bytes.len().
            let r = unsafe { fivebar_model_open_bytes(bytes.as_ptr(), cut, &mut m) };
            assert_eq!(r, code, "{cut} bytes: {}", last_error());
            if code == FIVEBAR_OK {
                // SAFETY: handle just opened, freed once.
                unsafe { fivebar_model_free(m) };
            } else {
                assert!(m.is_null());
                assert!(last_error().contains("(model bytes)"), "{}", last_error());
            }
        }
        // A data set is no model: the weights are missing.
        let csv = b"not safetensors at all";
        // SAFETY: valid buffer.
        let r = unsafe { fivebar_model_open_bytes(csv.as_ptr(), csv.len(), &mut m) };
        assert_eq!(r, FIVEBAR_BAD_MODEL);
    }

    #[test]
    fn a_panic_stops_at_the_boundary() {
        let r = guard(|| panic!("boom at the boundary"));
        assert_eq!(r, FIVEBAR_PANIC);
        assert!(last_error().contains("boom at the boundary"));
        assert_eq!(guard_value(5, || -> i32 { panic!("x") }), 5);
    }

    #[test]
    fn every_code_has_its_own_text_and_errors_are_per_thread() {
        let texts: Vec<String> = (0..=11)
            .map(|c| {
                // SAFETY: static strings.
                unsafe { CStr::from_ptr(fivebar_result_text(c)) }
                    .to_string_lossy()
                    .into_owned()
            })
            .collect();
        let mut unique = texts.clone();
        unique.sort();
        unique.dedup();
        assert_eq!(unique.len(), 12);
        assert!(!texts.iter().any(|t| t == "unknown result code"));
        // SAFETY: static string.
        let unknown = unsafe { CStr::from_ptr(fivebar_result_text(12)) };
        assert_eq!(unknown.to_str().unwrap(), "unknown result code");
        set_last_error("main thread's");
        std::thread::spawn(|| {
            assert_eq!(last_error(), "");
            set_last_error("other thread's");
        })
        .join()
        .unwrap();
        assert_eq!(last_error(), "main thread's");
        // SAFETY: static string.
        let v = unsafe { CStr::from_ptr(fivebar_version()) };
        assert_eq!(v.to_str().unwrap(), env!("CARGO_PKG_VERSION"));
    }

    #[test]
    fn threads_share_one_handle_and_get_the_same_bits() {
        struct Shared(*mut fivebar_model);
        // SAFETY: the handle is Sync (`handles_are_send_and_sync`); the raw
        // pointer only hides that from the compiler.
        unsafe impl Sync for Shared {}
        let m = Shared(open());
        let s = samples();
        let predict = |m: &Shared| {
            let mut xy = vec![0.0; 512];
            // SAFETY: live handle, buffers of the sizes passed.
            let r = unsafe {
                fivebar_predict(
                    m.0,
                    s.as_ptr(),
                    300,
                    std::ptr::null_mut(),
                    xy.as_mut_ptr(),
                    256,
                )
            };
            assert_eq!(r, FIVEBAR_OK);
            xy
        };
        let alone = predict(&m);
        std::thread::scope(|sc| {
            let hs: Vec<_> = (0..4)
                .map(|_| sc.spawn(|| (0..5).map(|_| predict(&m)).collect::<Vec<_>>()))
                .collect();
            for h in hs {
                for xy in h.join().unwrap() {
                    assert_eq!(xy, alone);
                }
            }
        });
        // SAFETY: the threads have ended; freed once.
        unsafe { fivebar_model_free(m.0) };
    }
}
