/**
 * @file fivebar.h
 * @brief C interface of fivebar's inference path: absolute position X(t), Y(t)
 * of a five-bar robot from one trial of force and relative-encoder samples.
 *
 * Link `libfivebar_capi.a` (with `-lpthread -ldl -lm`) or
 * `libfivebar_capi.so`, both built by `cargo build --release -p fivebar-capi`.
 * The library is fivebar without default features: the CNN-BiLSTM forward
 * pass and the preprocessing, nothing of training or the simulator.
 *
 * Use: open a model file written by `fivebar train` (fivebar_model_open or
 * fivebar_model_open_bytes), ask its sizes (fivebar_model_steps,
 * fivebar_model_input_count), call fivebar_predict once per trial, and free
 * the handle (fivebar_model_free). A prediction preprocesses the raw samples
 * exactly as `fivebar predict` does (resample onto T uniform steps from the
 * first to the last time stamp, the model's features, its stored z-score) and
 * gives the same numbers.
 *
 * Errors: every fallible function returns a fivebar_result; FIVEBAR_OK is 0.
 * fivebar_result_text names a code, fivebar_last_error says what exactly went
 * wrong (file, sample, column). No function aborts or unwinds into the caller:
 * a bug inside the library returns FIVEBAR_PANIC.
 *
 * Threads: a fivebar_model may be used from several threads at once. Each
 * handle holds its network and one workspace behind a mutex, so calls on one
 * handle run one after another; open one handle per thread to predict in
 * parallel. The last-error message is kept per thread. Only
 * fivebar_model_free must not race with other calls on the same handle.
 *
 * Units: time s, torques N m, forces N, encoder angles rad (at the link side,
 * any offset), positions mm.
 */
#ifndef FIVEBAR_H
#define FIVEBAR_H

#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

/**
 * Values per raw sample given to fivebar_predict, in this order:
 * time (s), tau1, tau4 (commanded motor torques, N m), Fx, Fy (force sensor,
 * N), enc1, enc2 (relative encoders at the link side, rad). The columns of a
 * `fivebar` CSV log without the labels x, y.
 */
#define FIVEBAR_SAMPLE_COLUMNS 7

/**
 * What a call did: FIVEBAR_OK, or why it failed.
 */
typedef enum fivebar_result {
    /** Success. */
    FIVEBAR_OK = 0,
    /** A pointer argument that must not be NULL was NULL. */
    FIVEBAR_NULL_PARAMETER = 1,
    /** The model file could not be read (missing, no permission, ...). */
    FIVEBAR_IO_ERROR = 2,
    /** Not a fivebar model file, or a damaged or unsupported one. */
    FIVEBAR_BAD_MODEL = 3,
    /** A length does not fit: fewer than 2 samples, `steps` is not
     * fivebar_model_steps(), or a buffer larger than memory. */
    FIVEBAR_BAD_LENGTH = 4,
    /** A sample is NaN or infinite. */
    FIVEBAR_NOT_FINITE = 5,
    /** The sample times do not increase strictly. */
    FIVEBAR_BAD_TIME = 6,
    /** An input lies so far outside the training data that the network
     * cannot represent it, or the prediction is not finite. */
    FIVEBAR_OUT_OF_RANGE = 7,
    /** The buffers overlap each other or a pointer is not aligned for
     * double. */
    FIVEBAR_BAD_BUFFER = 8,
    /** A bug in the library: an internal panic was caught (or an earlier one
     * left this handle unusable: free it and open the model again). Please
     * report it with fivebar_last_error(). */
    FIVEBAR_PANIC = 9,
    /** fivebar_rehome answered, but its verdict is unreliable: the result is
     * filled, the reasons are in its text and in fivebar_last_error(). */
    FIVEBAR_UNRELIABLE = 10,
    /** The calibration file could not be read, is not one, or was made for
     * other models. */
    FIVEBAR_BAD_CALIBRATION = 11
} fivebar_result;

/**
 * An opened model: the network, its preprocessing and normaliser, and a
 * workspace for one trial. Opaque; made by fivebar_model_open or
 * fivebar_model_open_bytes, released by fivebar_model_free.
 */
typedef struct fivebar_model fivebar_model;

/**
 * Opens the model file at `path` (a `model.safetensors` written by
 * `fivebar train`: weights plus the preprocessing and normaliser in its
 * metadata).
 *
 * @param path       NUL-terminated file name, in the platform's encoding.
 * @param model_out  Receives the new handle, or NULL on failure.
 * @return FIVEBAR_OK; FIVEBAR_NULL_PARAMETER; FIVEBAR_IO_ERROR if the file
 *         cannot be read; FIVEBAR_BAD_MODEL if it is not a usable model file;
 *         FIVEBAR_PANIC.
 */
fivebar_result fivebar_model_open(const char *path, fivebar_model **model_out);

/**
 * Opens a model file held in memory, for example one linked into the
 * program. The bytes are parsed and copied; the buffer may be freed as soon
 * as the call returns.
 *
 * @param bytes      The model file's contents.
 * @param len        Their length in bytes.
 * @param model_out  Receives the new handle, or NULL on failure.
 * @return FIVEBAR_OK; FIVEBAR_NULL_PARAMETER; FIVEBAR_BAD_MODEL;
 *         FIVEBAR_BAD_LENGTH if `len` is larger than any buffer;
 *         FIVEBAR_PANIC. Messages name the input "(model bytes)".
 */
fivebar_result fivebar_model_open_bytes(const uint8_t *bytes, size_t len,
                                        fivebar_model **model_out);

/**
 * Frees a handle and everything it holds. NULL is a no-op. The handle must
 * not be used afterwards, nor by another thread while it is being freed.
 *
 * @param model  A handle from fivebar_model_open or fivebar_model_open_bytes.
 */
void fivebar_model_free(fivebar_model *model);

/**
 * The number of input channels of the network: 2 (Fx, Fy), 4 (Fx, Fy, Enc1,
 * Enc2) or 12 (the paper's features). Informational: fivebar_predict always
 * takes the FIVEBAR_SAMPLE_COLUMNS raw columns and builds these itself.
 *
 * @param model  A handle.
 * @return The channel count, or 0 if `model` is NULL.
 */
size_t fivebar_model_input_count(const fivebar_model *model);

/**
 * The name of one input channel of the network, in input order: "Fx", "Fy",
 * "MA(Fx)", "MA(Fy)", "CUM(Fx)", "CUM(Fy)", "DIFF(Fx)", "DIFF(Fy)", "Enc1",
 * "Enc2", "Enc1cum", "Enc2cum" for the 12-input model.
 *
 * @param model  A handle.
 * @param index  0 .. fivebar_model_input_count(model) - 1.
 * @return A static NUL-terminated string (never freed), or NULL if `model` is
 *         NULL or `index` is out of range.
 */
const char *fivebar_model_input_name(const fivebar_model *model, size_t index);

/**
 * The number of steps T of every prediction: the model's sequence length
 * (256 for the paper's). Every trial, whatever its sample count, is resampled
 * onto T uniform steps from its first to its last time stamp.
 *
 * @param model  A handle.
 * @return T, or 0 if `model` is NULL.
 */
size_t fivebar_model_steps(const fivebar_model *model);

/**
 * Predicts the absolute position X(t), Y(t) of one trial from its raw
 * samples, with the preprocessing of `fivebar predict` (resampling, features,
 * z-score), one sequence at a time (B = 1).
 *
 * @param model      A handle.
 * @param samples    `n_samples` rows of FIVEBAR_SAMPLE_COLUMNS doubles,
 *                   row-major: time, tau1, tau4, Fx, Fy, enc1, enc2. Every
 *                   value finite, time strictly increasing.
 * @param n_samples  The number of rows, at least 2.
 * @param time_s     Receives the `steps` resampled times (s), or NULL if not
 *                   wanted.
 * @param xy_mm      Receives `2 * steps` doubles: X, Y (mm) of each step,
 *                   interleaved (x0, y0, x1, y1, ...).
 * @param steps      The length of the outputs in steps; must equal
 *                   fivebar_model_steps(model).
 * @return FIVEBAR_OK; FIVEBAR_NULL_PARAMETER (`model`, `samples` or `xy_mm`);
 *         FIVEBAR_BAD_LENGTH; FIVEBAR_NOT_FINITE; FIVEBAR_BAD_TIME;
 *         FIVEBAR_OUT_OF_RANGE; FIVEBAR_BAD_BUFFER if outputs overlap each
 *         other or the samples; FIVEBAR_PANIC. On failure the outputs are not
 *         written.
 */
fivebar_result fivebar_predict(const fivebar_model *model, const double *samples,
                               size_t n_samples, double *time_s, double *xy_mm,
                               size_t steps);

/**
 * Where one trial lies outside what the model was trained on: a sample rate
 * below the slowest it was trained on or more than 4x its own, time stamps
 * off any grid or jittered beyond what is undone, more dropped samples, another
 * length, a force reading at rest (a bias) or a force noise beyond its
 * training data's (the data record of the model file; a file without one is
 * compared by its rate alone). A prediction of such a trial is still made by
 * fivebar_predict, but expect a larger error. The same sentences as
 * `fivebar predict` prints.
 *
 * @param model      A handle.
 * @param samples    As for fivebar_predict.
 * @param n_samples  As for fivebar_predict.
 * @param text       Receives the warnings, one sentence each, joined by "; ",
 *                   NUL-terminated ("" when there are none), cut to fit
 *                   `capacity` bytes; may be NULL when `capacity` is 0.
 * @param capacity   The size of `text` in bytes.
 * @param count      Receives the number of warnings: 0 when the trial lies
 *                   inside.
 * @return FIVEBAR_OK; FIVEBAR_NULL_PARAMETER (`model`, `samples`, `count`, or
 *         `text` with a non-zero `capacity`); FIVEBAR_BAD_LENGTH;
 *         FIVEBAR_NOT_FINITE; FIVEBAR_BAD_TIME; FIVEBAR_BAD_BUFFER if
 *         `samples` is not aligned for double; FIVEBAR_PANIC.
 */
fivebar_result fivebar_check(const fivebar_model *model, const double *samples,
                             size_t n_samples, char *text, size_t capacity,
                             size_t *count);

/**
 * The models of a re-home (their ensemble: the mean of their start estimates)
 * and the calibration of its 95 % region. Opaque; made by
 * fivebar_rehomer_open, released by fivebar_rehomer_free. Like a model handle
 * it may be used from several threads (calls run one after another).
 */
typedef struct fivebar_rehomer fivebar_rehomer;

/**
 * Opens a re-homer.
 *
 * @param model_paths       `n_models` NUL-terminated model file names.
 * @param n_models          At least 1.
 * @param calibration_path  The JSON file `fivebar calibrate` wrote for exactly
 *                          these models (in any order), or NULL: then there
 *                          is no region and every verdict is unreliable.
 * @param rehomer_out       Receives the new handle, or NULL on failure.
 * @return FIVEBAR_OK; FIVEBAR_NULL_PARAMETER; FIVEBAR_BAD_LENGTH (no models);
 *         FIVEBAR_IO_ERROR; FIVEBAR_BAD_MODEL; FIVEBAR_BAD_CALIBRATION;
 *         FIVEBAR_PANIC.
 */
fivebar_result fivebar_rehomer_open(const char *const *model_paths,
                                    size_t n_models,
                                    const char *calibration_path,
                                    fivebar_rehomer **rehomer_out);

/**
 * Frees a handle from fivebar_rehomer_open. NULL is a no-op. The handle must
 * not be used afterwards, nor by another thread while it is freed.
 *
 * @param rehomer  A handle or NULL.
 */
void fivebar_rehomer_free(fivebar_rehomer *rehomer);

/**
 * The answer of fivebar_rehome. The region fields are NaN without a
 * calibration.
 */
typedef struct fivebar_rehome_result {
    /** The absolute start x, y at t = 0, mm. */
    double start_mm[2];
    /** The absolute motor angles theta1, theta4 at t = 0, rad, in (-pi, pi]. */
    double theta_rad[2];
    /** Offsets to add to the first trial's enc1, enc2 to get theta1, theta4,
     * rad; for trial i they are theta_rad minus its enc(0). */
    double encoder_offsets_rad[2];
    /** The 95 % region per axis: the start within +- these, mm. */
    double half_width_mm[2];
    /** The start point's 95 % region: the ellipse of these semi-axes (x, y)
     * around the estimate, mm. */
    double ellipse_mm[2];
    /** half_width_mm mapped to theta1, theta4 through the inverse Jacobian, rad. */
    double theta_half_width_rad[2];
    /** The models' disagreement (sample standard deviation of their starts),
     * mm; 0 for one model. */
    double disagreement_mm[2];
    /** Models pooled. */
    size_t models;
    /** Trials pooled. */
    size_t trials;
} fivebar_rehome_result;

/**
 * Restores the absolute reference from `n_trials` trials taken at the same
 * unknown start, as `fivebar rehome` does: the start, its calibrated 95 %
 * region, and a verdict. The verdict is unreliable, with every reason, when
 * there is no calibration, when the start's ellipse reaches further than
 * `max_region_mm`, when a trial lies outside the models' training data (the
 * sentences of fivebar_check: timing, force channels, torques, force peaks,
 * force per joint acceleration, encoder travel), or when the models describe
 * different robots or profiles.
 *
 * @param rehomer        A handle.
 * @param samples        `n_trials` pointers, each to `n_samples[i]` rows of
 *                       FIVEBAR_SAMPLE_COLUMNS doubles (as for fivebar_predict).
 * @param n_samples      `n_trials` row counts.
 * @param n_trials       At least 1.
 * @param max_region_mm  The largest semi-axis of the ellipse a controller
 *                       accepts, mm (the CLI's default is 5).
 * @param result         Receives the answer (also when unreliable).
 * @param text           Receives the reasons, joined by "; ", NUL-terminated
 *                       ("" for ok), cut to fit `capacity`; may be NULL when
 *                       `capacity` is 0.
 * @param capacity       The size of `text` in bytes.
 * @param count          Receives the number of reasons.
 * @return FIVEBAR_OK (verdict ok); FIVEBAR_UNRELIABLE (answered, verdict
 *         unreliable); FIVEBAR_NULL_PARAMETER; FIVEBAR_BAD_LENGTH;
 *         FIVEBAR_NOT_FINITE; FIVEBAR_BAD_TIME; FIVEBAR_OUT_OF_RANGE (also a
 *         `max_region_mm` that is not positive); FIVEBAR_BAD_BUFFER;
 *         FIVEBAR_PANIC. On other failures the outputs are not written.
 */
fivebar_result fivebar_rehome(const fivebar_rehomer *rehomer,
                              const double *const *samples,
                              const size_t *n_samples, size_t n_trials,
                              double max_region_mm,
                              fivebar_rehome_result *result, char *text,
                              size_t capacity, size_t *count);

/**
 * What exactly went wrong in this thread's last failed call (the file, the
 * sample and column, the expected length, ...), in English, without a trailing
 * newline; "" if no call on this thread has failed yet. Successful calls do not
 * change it.
 *
 * @return A NUL-terminated string owned by the library, valid until the next
 *         failed call on the same thread; never NULL.
 */
const char *fivebar_last_error(void);

/**
 * A short static description of a result code, for example
 * "a sample is NaN or infinite" for FIVEBAR_NOT_FINITE.
 *
 * @param code  A fivebar_result value (any int is accepted).
 * @return A static NUL-terminated string; "unknown result code" for values
 *         that are not a fivebar_result.
 */
const char *fivebar_result_text(int code);

/**
 * The library version, for example "0.1.0".
 *
 * @return A static NUL-terminated string.
 */
const char *fivebar_version(void);

#ifdef __cplusplus
}
#endif

#endif /* FIVEBAR_H */
