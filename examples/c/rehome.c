/*
 * rehome.c: re-homing through fivebar's C interface. Restores the absolute
 * reference from the trials of one CSV log, all taken at the same unknown
 * start, with an ensemble of models and its calibration; prints what `fivebar
 * rehome --json` gives (start, region, angles, offsets, verdict and reasons)
 * as `key: values` lines on stdout.
 *
 * Build (from the repository root):
 *   cargo build --release -p fivebar-capi
 *   cc -std=c99 -O2 -Wall -Wextra -pedantic -I src/capi/include \
 *      examples/c/rehome.c target/release/libfivebar_capi.a \
 *      -lpthread -ldl -lm -Wl,--gc-sections -o target/release/rehome_c
 * Run:
 *   target/release/rehome_c calibration.json lost.csv A.safetensors B.safetensors
 * (calibration "-": none, so the verdict is unreliable). Exit code 0: ok;
 * 3: unreliable; 1: an error; 2: usage. The log is read by csvlog.h.
 */
#include "csvlog.h"

int main(int argc, char **argv) {
    if (argc < 4) {
        fprintf(stderr,
                "usage: %s CALIBRATION.json|- LOG.csv MODEL.safetensors [MODEL...]\n",
                argv[0]);
        return 2;
    }
    const char *cal = strcmp(argv[1], "-") == 0 ? NULL : argv[1];
    const char *csv = argv[2];
    size_t n_models = (size_t)(argc - 3);
    fivebar_rehomer *rehomer = NULL;
    struct log log = {NULL, 0};
    const double **samples = NULL;
    size_t *lens = NULL;
    int status = 1;
    fivebar_result r =
        fivebar_rehomer_open((const char *const *)(argv + 3), n_models, cal, &rehomer);
    if (r != FIVEBAR_OK) {
        fprintf(stderr, "error: %s (%s)\n", fivebar_last_error(), fivebar_result_text((int)r));
        goto done;
    }
    if (read_log(csv, &log)) goto done;
    samples = malloc((log.n ? log.n : 1) * sizeof *samples);
    lens = malloc((log.n ? log.n : 1) * sizeof *lens);
    if (!samples || !lens) {
        fprintf(stderr, "error: out of memory\n");
        goto done;
    }
    for (size_t i = 0; i < log.n; ++i) {
        samples[i] = log.trials[i].samples;
        lens[i] = log.trials[i].n;
    }
    fivebar_rehome_result res;
    char reasons[4096];
    size_t count = 0;
    r = fivebar_rehome(rehomer, samples, lens, log.n, 5.0, &res, reasons, sizeof reasons,
                       &count);
    if (r != FIVEBAR_OK && r != FIVEBAR_UNRELIABLE) {
        fprintf(stderr, "error: %s: %s (%s)\n", csv, fivebar_last_error(),
                fivebar_result_text((int)r));
        goto done;
    }
    printf("verdict: %s\n", r == FIVEBAR_OK ? "ok" : "unreliable");
    printf("models: %zu\ntrials: %zu\n", res.models, res.trials);
    printf("start_mm: %.4f,%.4f\n", res.start_mm[0], res.start_mm[1]);
    printf("half_width_mm: %.4f,%.4f\n", res.half_width_mm[0], res.half_width_mm[1]);
    printf("ellipse_mm: %.4f,%.4f\n", res.ellipse_mm[0], res.ellipse_mm[1]);
    printf("theta_rad: %.6f,%.6f\n", res.theta_rad[0], res.theta_rad[1]);
    printf("encoder_offsets_rad: %.6f,%.6f\n", res.encoder_offsets_rad[0],
           res.encoder_offsets_rad[1]);
    printf("reasons: %zu%s%s\n", count, count ? ": " : "", reasons);
    status = r == FIVEBAR_OK ? 0 : 3;

done:
    free(lens);
    free(samples);
    log_free(&log);
    fivebar_rehomer_free(rehomer);
    return status;
}
