/*
 * predict.c: fivebar's C interface on one CSV log. Prints the absolute
 * position X(t), Y(t) of every trial as CSV `trial,sample,time_s,x_mm,y_mm`
 * on stdout: the numbers `fivebar predict` writes for the same model and log
 * (its columns sequence, sample, time_s, x_pred_mm, y_pred_mm).
 *
 * Build (from the repository root):
 *   cargo build --release -p fivebar-capi
 *   cc -std=c99 -O2 -Wall -Wextra -pedantic -I src/capi/include \
 *      examples/c/predict.c target/release/libfivebar_capi.a \
 *      -lpthread -ldl -lm -Wl,--gc-sections -o target/release/predict_c
 * Run:
 *   target/release/predict_c runs/paper/model.safetensors log.csv > xy.csv
 *
 * The log is read by csvlog.h (the CSV of `fivebar export-csv`).
 */
#include "csvlog.h"

/* Predicts one trial and prints its rows, after a warning on stderr if the
 * trial lies outside the model's training data; 0 on success. */
static int predict_trial(const fivebar_model *model, const struct trial *t,
                         size_t index, const char *csv, double *time_s,
                         double *xy_mm, size_t steps) {
    char warnings[1024];
    size_t count = 0;
    fivebar_result r = fivebar_check(model, t->samples, t->n, warnings,
                                     sizeof warnings, &count);
    if (r == FIVEBAR_OK && count > 0)
        fprintf(stderr, "warning: %s: trial %zu: %s; expect a larger error\n", csv,
                index, warnings);
    r = fivebar_predict(model, t->samples, t->n, time_s, xy_mm, steps);
    if (r != FIVEBAR_OK) {
        fprintf(stderr, "error: %s: trial %zu: %s (%s)\n", csv, index,
                fivebar_last_error(), fivebar_result_text((int)r));
        return -1;
    }
    for (size_t k = 0; k < steps; ++k)
        printf("%zu,%zu,%.6f,%.4f,%.4f\n", index, k, time_s[k], xy_mm[2 * k],
               xy_mm[2 * k + 1]);
    return 0;
}

int main(int argc, char **argv) {
    if (argc != 3) {
        fprintf(stderr, "usage: %s MODEL.safetensors LOG.csv > predictions.csv\n",
                argv[0]);
        return 2;
    }
    const char *csv = argv[2];
    fivebar_model *model = NULL;
    if (fivebar_model_open(argv[1], &model) != FIVEBAR_OK) {
        fprintf(stderr, "error: %s\n", fivebar_last_error());
        return 1;
    }
    size_t steps = fivebar_model_steps(model);
    double *time_s = malloc(steps * sizeof *time_s);
    double *xy_mm = malloc(2 * steps * sizeof *xy_mm);
    int status = 1;
    struct log log = {NULL, 0};
    if (!time_s || !xy_mm) {
        fprintf(stderr, "error: out of memory\n");
        goto done;
    }
    if (read_log(csv, &log)) goto done;
    printf("trial,sample,time_s,x_mm,y_mm\n");
    for (size_t i = 0; i < log.n; ++i)
        if (predict_trial(model, &log.trials[i], i, csv, time_s, xy_mm, steps)) goto done;
    fprintf(stderr, "predicted %zu trials x %zu steps with fivebar %s\n", log.n, steps,
            fivebar_version());
    status = 0;

done:
    log_free(&log);
    free(xy_mm);
    free(time_s);
    fivebar_model_free(model);
    return status;
}
