/*
 * json_reader.h: the small JSON reader the C example controllers share (numbers, strings,
 * arrays, objects: what a scenario or a scene file holds), header-only. Not a general JSON
 * library: string escapes other than \\ and \/ are kept as written (the files' keys and paths
 * here hold none).
 */
#ifndef DUALARM_EXAMPLE_JSON_READER_H
#define DUALARM_EXAMPLE_JSON_READER_H

#include <ctype.h>
#include <stdlib.h>
#include <string.h>

typedef enum { J_NULL, J_BOOL, J_NUM, J_STR, J_ARR, J_OBJ } jkind;

typedef struct jval {
    jkind kind;
    double num;
    char *str;
    struct jval *items;
    char **keys;
    size_t len;
} jval;

static inline void jfree(jval *v) {
    for (size_t i = 0; i < v->len; i++) {
        jfree(&v->items[i]);
        if (v->keys) free(v->keys[i]);
    }
    free(v->items);
    free(v->keys);
    free(v->str);
}

static inline void jskip(const char **s) {
    while (isspace((unsigned char)**s)) (*s)++;
}

/* A string's text; the two escapes a path can hold here (\\ and \/) undone, others kept. */
static inline int jstring(const char **s, char **out) {
    if (**s != '"') return -1;
    const char *start = ++*s;
    while (**s && **s != '"') *s += (**s == '\\' && (*s)[1]) ? 2 : 1;
    if (**s != '"') return -1;
    size_t n = (size_t)(*s - start), k = 0;
    *out = malloc(n + 1);
    if (!*out) return -1;
    for (size_t i = 0; i < n; i++) {
        if (start[i] == '\\' && i + 1 < n && (start[i + 1] == '\\' || start[i + 1] == '/')) i++;
        (*out)[k++] = start[i];
    }
    (*out)[k] = 0;
    (*s)++;
    return 0;
}

static inline int jparse(const char **s, jval *out, int depth) {
    memset(out, 0, sizeof *out);
    if (depth > 64) return -1;
    jskip(s);
    if (**s == '{' || **s == '[') {
        char close = **s == '{' ? '}' : ']';
        size_t cap = 0;
        out->kind = close == '}' ? J_OBJ : J_ARR;
        (*s)++;
        jskip(s);
        if (**s == close) return (*s)++, 0;
        for (;;) {
            char *key = NULL;
            jskip(s);
            if (out->kind == J_OBJ) {
                if (jstring(s, &key)) return -1;
                jskip(s);
                if (*(*s)++ != ':') return free(key), -1;
            }
            if (out->len == cap) {
                cap = cap ? 2 * cap : 4;
                jval *items = realloc(out->items, cap * sizeof *items);
                char **keys = out->kind == J_OBJ ? realloc(out->keys, cap * sizeof *keys) : NULL;
                if (items) out->items = items;
                if (keys) out->keys = keys;
                if (!items || (out->kind == J_OBJ && !keys)) return free(key), -1;
            }
            if (out->kind == J_OBJ) out->keys[out->len] = key;
            if (jparse(s, &out->items[out->len++], depth + 1)) return -1;
            jskip(s);
            if (**s == ',') {
                (*s)++;
                continue;
            }
            return *(*s)++ == close ? 0 : -1;
        }
    }
    if (**s == '"') {
        out->kind = J_STR;
        return jstring(s, &out->str);
    }
    if (!strncmp(*s, "true", 4) || !strncmp(*s, "false", 5)) {
        out->kind = J_BOOL;
        out->num = **s == 't';
        *s += **s == 't' ? 4 : 5;
        return 0;
    }
    if (!strncmp(*s, "null", 4)) return *s += 4, 0;
    char *end;
    out->kind = J_NUM;
    out->num = strtod(*s, &end); /* the shortest round-trip text: the exact double */
    if (end == *s) return -1;
    *s = end;
    return 0;
}

static inline const jval *jget(const jval *v, const char *key) {
    if (!v || v->kind != J_OBJ) return NULL;
    for (size_t i = 0; i < v->len; i++)
        if (!strcmp(v->keys[i], key)) return &v->items[i];
    return NULL;
}

static inline const jval *jat(const jval *v, size_t i) {
    return v && v->kind == J_ARR && i < v->len ? &v->items[i] : NULL;
}

/* `n` numbers of array `v` into out, or `dflt` (n values) when `v` is absent; -1 if neither. */
static inline int numbers(const jval *v, double *out, size_t n, const double *dflt) {
    if (!v && dflt) {
        memcpy(out, dflt, n * sizeof *out);
        return 0;
    }
    if (!v || v->kind != J_ARR || v->len != n) return -1;
    for (size_t i = 0; i < n; i++) {
        if (v->items[i].kind != J_NUM) return -1;
        out[i] = v->items[i].num;
    }
    return 0;
}

static inline int number(const jval *v, double *out) {
    if (!v || v->kind != J_NUM) return -1;
    *out = v->num;
    return 0;
}

#endif /* DUALARM_EXAMPLE_JSON_READER_H */
