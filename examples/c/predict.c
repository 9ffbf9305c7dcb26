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
 * The log has a header line naming at least the columns
 * time,tau1,tau4,Fx,Fy,enc1,enc2 (any order, more columns ignored), one trial
 * per file or several with a `trial` column (rows of a trial contiguous);
 * lines starting with '#' are comments. This is the CSV of `fivebar
 * export-csv`; the reader here is a plain one for the example, the library
 * itself takes samples, not files.
 */
#include <errno.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fivebar.h"

/* The raw columns fivebar_predict takes, in its order. */
static const char *const COLUMNS[FIVEBAR_SAMPLE_COLUMNS] = {
    "time", "tau1", "tau4", "Fx", "Fy", "enc1", "enc2"};

/* The whole file as one NUL-terminated buffer, or NULL (errno set). */
static char *read_file(const char *path) {
    FILE *f = fopen(path, "rb");
    if (!f) return NULL;
    size_t cap = 1 << 16, len = 0;
    char *buf = malloc(cap);
    while (buf) {
        len += fread(buf + len, 1, cap - len - 1, f);
        if (ferror(f)) { free(buf); buf = NULL; break; }
        if (feof(f)) { buf[len] = '\0'; break; }
        char *bigger = realloc(buf, cap *= 2);
        if (!bigger) free(buf);
        buf = bigger;
    }
    fclose(f);
    return buf;
}

/* Splits `line` in place at commas into at most `max` trimmed cells. */
static size_t split(char *line, char **cells, size_t max) {
    size_t n = 0;
    for (char *p = line;; ++p) {
        char *end = strchr(p, ',');
        if (end) *end = '\0';
        while (*p == ' ' || *p == '\t') ++p;
        char *q = p + strlen(p);
        while (q > p && (q[-1] == ' ' || q[-1] == '\t' || q[-1] == '\r')) *--q = '\0';
        if (n < max) cells[n] = p;
        ++n;
        if (!end) return n;
        p = end;
    }
}

/* The samples of the trial being read. */
struct trial {
    double *samples; /* (n, FIVEBAR_SAMPLE_COLUMNS), row-major */
    size_t n, cap;
};

static int push(struct trial *t, const double row[FIVEBAR_SAMPLE_COLUMNS]) {
    if (t->n == t->cap) {
        size_t cap = t->cap ? 2 * t->cap : 1024;
        double *s = realloc(t->samples, cap * FIVEBAR_SAMPLE_COLUMNS * sizeof *s);
        if (!s) return -1;
        t->samples = s;
        t->cap = cap;
    }
    memcpy(t->samples + t->n * FIVEBAR_SAMPLE_COLUMNS, row,
           FIVEBAR_SAMPLE_COLUMNS * sizeof *row);
    t->n++;
    return 0;
}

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

enum { MAX_CELLS = 64 };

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
    char *text = read_file(csv);
    int status = 1;
    struct trial t = {NULL, 0, 0};
    if (!time_s || !xy_mm) {
        fprintf(stderr, "error: out of memory\n");
        goto done;
    }
    if (!text) {
        fprintf(stderr, "error: %s: %s\n", csv, strerror(errno));
        goto done;
    }

    printf("trial,sample,time_s,x_mm,y_mm\n");
    int col[FIVEBAR_SAMPLE_COLUMNS];
    int trial_col = -1;
    size_t header_cells = 0, line_no = 0, trials = 0;
    const char *current = ""; /* the trial id of the rows in t, inside text */
    char *cells[MAX_CELLS];
    for (char *line = text, *next; line; line = next) {
        next = strchr(line, '\n');
        if (next) *next++ = '\0';
        ++line_no;
        while (*line == ' ' || *line == '\t') ++line;
        if (*line == '\0' || *line == '\r' || *line == '#') continue;
        size_t n = split(line, cells, MAX_CELLS);
        if (n > MAX_CELLS) {
            fprintf(stderr, "error: %s:%zu: more than %d cells\n", csv, line_no, MAX_CELLS);
            goto done;
        }
        if (header_cells == 0) {
            header_cells = n;
            for (int c = 0; c < FIVEBAR_SAMPLE_COLUMNS; ++c) {
                col[c] = -1;
                for (size_t k = 0; k < n; ++k)
                    if (strcmp(cells[k], COLUMNS[c]) == 0) col[c] = (int)k;
                if (col[c] < 0) {
                    fprintf(stderr, "error: %s:%zu: missing column \"%s\" in the header\n",
                            csv, line_no, COLUMNS[c]);
                    goto done;
                }
            }
            for (size_t k = 0; k < n; ++k)
                if (strcmp(cells[k], "trial") == 0) trial_col = (int)k;
            continue;
        }
        if (n != header_cells) {
            fprintf(stderr, "error: %s:%zu: %zu cells, the header has %zu\n", csv,
                    line_no, n, header_cells);
            goto done;
        }
        const char *id = trial_col >= 0 ? cells[trial_col] : "";
        if (t.n > 0 && strcmp(id, current) != 0) {
            if (predict_trial(model, &t, trials++, csv, time_s, xy_mm, steps)) goto done;
            t.n = 0;
        }
        current = id;
        double row[FIVEBAR_SAMPLE_COLUMNS];
        for (int c = 0; c < FIVEBAR_SAMPLE_COLUMNS; ++c) {
            char *end;
            row[c] = strtod(cells[col[c]], &end);
            if (end == cells[col[c]] || *end != '\0') {
                fprintf(stderr, "error: %s:%zu: column \"%s\": \"%s\" is not a number\n",
                        csv, line_no, COLUMNS[c], cells[col[c]]);
                goto done;
            }
        }
        if (push(&t, row)) {
            fprintf(stderr, "error: out of memory\n");
            goto done;
        }
    }
    if (header_cells == 0) {
        fprintf(stderr, "error: %s: empty file (no header line)\n", csv);
        goto done;
    }
    if (t.n > 0 && predict_trial(model, &t, trials++, csv, time_s, xy_mm, steps)) goto done;
    fprintf(stderr, "predicted %zu trials x %zu steps with fivebar %s\n", trials, steps,
            fivebar_version());
    status = 0;

done:
    free(t.samples);
    free(text);
    free(xy_mm);
    free(time_s);
    fivebar_model_free(model);
    return status;
}
