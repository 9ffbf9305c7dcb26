/*
 * csvlog.h: a plain CSV log reader for the C examples (predict.c, rehome.c).
 * The library takes samples, not files; this reads the CSV of `fivebar
 * export-csv`: a header line naming at least the columns
 * time,tau1,tau4,Fx,Fy,enc1,enc2 (any order, more columns ignored), one trial
 * per file or several with a `trial` column (rows of a trial contiguous);
 * lines starting with '#' are comments.
 */
#ifndef FIVEBAR_EXAMPLES_CSVLOG_H
#define FIVEBAR_EXAMPLES_CSVLOG_H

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

enum { MAX_CELLS = 64 };

/* The trials of a log. */
struct log {
    struct trial *trials;
    size_t n;
};

static void log_free(struct log *l) {
    for (size_t i = 0; i < l->n; ++i) free(l->trials[i].samples);
    free(l->trials);
    l->trials = NULL;
    l->n = 0;
}

/* Appends an empty trial; NULL when out of memory. */
static struct trial *log_new_trial(struct log *l) {
    struct trial *t = realloc(l->trials, (l->n + 1) * sizeof *t);
    if (!t) return NULL;
    l->trials = t;
    t = &l->trials[l->n++];
    t->samples = NULL;
    t->n = t->cap = 0;
    return t;
}

/* Reads every trial of the CSV log `csv` into `out`; 0 on success, else -1
 * after a message on stderr (and `out` holds what was read: log_free it). */
static int read_log(const char *csv, struct log *out) {
    out->trials = NULL;
    out->n = 0;
    char *text = read_file(csv);
    if (!text) {
        fprintf(stderr, "error: %s: %s\n", csv, strerror(errno));
        return -1;
    }
    int status = -1;
    int col[FIVEBAR_SAMPLE_COLUMNS];
    int trial_col = -1;
    size_t header_cells = 0, line_no = 0;
    const char *current = ""; /* the trial id of the last row, inside text */
    struct trial *t = NULL;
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
        if (!t || strcmp(id, current) != 0) {
            t = log_new_trial(out);
            if (!t) {
                fprintf(stderr, "error: out of memory\n");
                goto done;
            }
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
        if (push(t, row)) {
            fprintf(stderr, "error: out of memory\n");
            goto done;
        }
    }
    if (header_cells == 0) {
        fprintf(stderr, "error: %s: empty file (no header line)\n", csv);
        goto done;
    }
    status = 0;
done:
    /* `current` points into text: the trials hold copies of the numbers. */
    free(text);
    return status;
}

#endif /* FIVEBAR_EXAMPLES_CSVLOG_H */
