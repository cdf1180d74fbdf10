/* The model's variables and the values the front end holds (see model_table.h). */
#ifndef _GNU_SOURCE
#define _GNU_SOURCE
#endif
#include "model_table.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>

static const char *const TYPE_NAMES[N_TYPES] = {"Real", "Integer", "Boolean", "String"};

const char *type_name(int type) { return type >= 0 && type < N_TYPES ? TYPE_NAMES[type] : "?"; }

static int type_of_letter(char letter) {
    switch (letter) {
    case 'R': return TYPE_REAL;
    case 'I':
    case 'E': return TYPE_INTEGER;
    case 'B': return TYPE_BOOLEAN;
    default: return TYPE_STRING;
    }
}

static int add_category(Model *m, const char *name) {
    char **grown = realloc(m->categories, (m->n_categories + 1) * sizeof *grown);
    if (!grown) return 0;
    m->categories = grown;
    if (!(m->categories[m->n_categories] = strdup(name))) return 0;
    m->n_categories++;
    return 1;
}

static int add_variable(Model *m, size_t *capacity, char *fields[6]) {
    if (m->n_vars == *capacity) {
        *capacity = *capacity ? 2 * *capacity : 64;
        Variable *grown = realloc(m->vars, *capacity * sizeof *grown);
        if (!grown) return 0;
        m->vars = grown;
    }
    Variable *v = &m->vars[m->n_vars];
    v->type = type_of_letter(fields[1][0]);
    v->vr = (fmi2ValueReference)strtoul(fields[2], NULL, 10);
    v->causality = fields[3][0];
    v->variability = fields[4][0];
    v->slot = m->n_of_type[v->type]++;
    v->enumeration = fields[1][0] == 'E';
    v->deps = NULL;
    v->n_deps = 0;
    v->all_knowns = 1;
    if (!(v->name = strdup(fields[5]))) return 0;
    m->n_vars++;
    return 1;
}

/* "depends INDEX INDEX..." (1-based ModelVariables indices, all read before): the output's
 * dependencies; 0 when out of memory. A malformed line leaves the output depending on every
 * known, which is never wrong, only slower. */
static int add_dependencies(Model *m, char *rest) {
    char *save = NULL;
    char *first = strtok_r(rest, "\t", &save);
    size_t output = first ? strtoul(first, NULL, 10) : 0;
    if (output < 1 || output > m->n_vars) return 1;
    Variable *v = &m->vars[output - 1];
    size_t *deps = malloc((m->n_vars + 1) * sizeof *deps), n = 0;
    if (!deps) return 0;
    for (char *tok = strtok_r(NULL, "\t", &save); tok; tok = strtok_r(NULL, "\t", &save)) {
        size_t k = strtoul(tok, NULL, 10);
        if (k < 1 || k > m->n_vars || n == m->n_vars) {
            free(deps);
            return 1;
        }
        deps[n++] = k - 1;
    }
    free(v->deps);
    v->deps = deps;
    v->n_deps = n;
    v->all_knowns = 0;
    return 1;
}

/* One line of the table; 0 when out of memory. */
static int read_line(Model *m, char *line, size_t *capacity) {
    if (strncmp(line, "depends\t", 8) == 0) return add_dependencies(m, line + 8);
    char *fields[6] = {0}, *save = NULL;
    int n = 0;
    for (char *tok = strtok_r(line, "\t", &save); tok && n < 6; tok = strtok_r(NULL, "\t", &save))
        fields[n++] = tok;
    if (n == 2 && strcmp(fields[0], "guid") == 0) {
        snprintf(m->guid, sizeof m->guid, "%s", fields[1]);
    } else if (n == 3 && strcmp(fields[0], "slave") == 0) {
        snprintf(m->slave_module, sizeof m->slave_module, "%s", fields[1]);
        snprintf(m->slave_class, sizeof m->slave_class, "%s", fields[2]);
    } else if (n == 2 && strcmp(fields[0], "independent") == 0) {
        m->has_independent = 1;
        m->independent_vr = (fmi2ValueReference)strtoul(fields[1], NULL, 10);
    } else if (n == 2 && strcmp(fields[0], "category") == 0) {
        return add_category(m, fields[1]);
    } else if (n == 6 && strcmp(fields[0], "var") == 0) {
        return add_variable(m, capacity, fields);
    }
    return 1;
}

static void build_index(Model *m) {
    for (int t = 0; t < N_TYPES; ++t) {
        size_t top = 0;
        for (size_t i = 0; i < m->n_vars; ++i)
            if (m->vars[i].type == t && (size_t)m->vars[i].vr + 1 > top) top = (size_t)m->vars[i].vr + 1;
        if (top == 0 || top > 1000000) continue;
        m->index[t] = calloc(top, sizeof *m->index[t]);
        if (!m->index[t]) continue;
        m->index_size[t] = top;
        for (size_t i = 0; i < m->n_vars; ++i)
            if (m->vars[i].type == t && !m->index[t][m->vars[i].vr])
                m->index[t][m->vars[i].vr] = (unsigned)i + 1;
    }
}

void model_load(Model *m, const char *dir) {
    char path[4096];
    snprintf(path, sizeof path, "%s/fmi2_variables.txt", dir);
    FILE *f = fopen(path, "r");
    if (!f) return;
    char line[4096];
    size_t capacity = 0;
    int ok = 1;
    while (ok && fgets(line, sizeof line, f)) {
        line[strcspn(line, "\r\n")] = 0;
        ok = read_line(m, line, &capacity);
    }
    fclose(f);
    if (!ok) return; /* out of memory: not loaded */
    build_index(m);
    m->loaded = 1;
}

void model_free(Model *m) {
    for (size_t i = 0; i < m->n_vars; ++i) {
        free(m->vars[i].name);
        free(m->vars[i].deps);
    }
    for (size_t i = 0; i < m->n_categories; ++i) free(m->categories[i]);
    free(m->vars);
    free(m->categories);
    for (int t = 0; t < N_TYPES; ++t) free(m->index[t]);
}

const Variable *model_find(const Model *m, int type, fmi2ValueReference vr,
                           const Variable **other_type) {
    *other_type = NULL;
    if (m->index[type] && vr < m->index_size[type] && m->index[type][vr])
        return &m->vars[m->index[type][vr] - 1];
    for (size_t i = 0; i < m->n_vars; ++i) {
        if (m->vars[i].vr != vr) continue;
        if (m->vars[i].type == type) return &m->vars[i];
        *other_type = &m->vars[i];
    }
    return NULL;
}

int model_computes(const Variable *v) { return v->causality != 'p' && v->causality != 'i'; }

/* --- values --------------------------------------------------------------------------------- */
int values_init(Values *v, const Model *m) {
    memset(v, 0, sizeof *v);
    size_t n[3] = {m->n_of_type[TYPE_REAL], m->n_of_type[TYPE_INTEGER], m->n_of_type[TYPE_BOOLEAN]};
    v->reals = calloc(n[0] + 1, sizeof *v->reals);
    v->integers = calloc(n[1] + 1, sizeof *v->integers);
    v->booleans = calloc(n[2] + 1, sizeof *v->booleans);
    int ok = v->reals && v->integers && v->booleans;
    for (int t = 0; t < 3; ++t) {
        v->dirty[t] = calloc(n[t] + 1, sizeof *v->dirty[t]);
        v->is_dirty[t] = calloc(n[t] + 1, 1);
        ok = ok && v->dirty[t] && v->is_dirty[t];
    }
    return ok;
}

void values_free(Values *v) {
    free(v->reals);
    free(v->integers);
    free(v->booleans);
    for (int t = 0; t < 3; ++t) {
        free(v->dirty[t]);
        free(v->is_dirty[t]);
    }
    memset(v, 0, sizeof *v);
}

void values_set(Values *v, int type, size_t slot, const void *value, size_t i) {
    switch (type) {
    case TYPE_REAL: v->reals[slot] = ((const fmi2Real *)value)[i]; break;
    case TYPE_INTEGER: v->integers[slot] = ((const fmi2Integer *)value)[i]; break;
    case TYPE_BOOLEAN: v->booleans[slot] = ((const fmi2Boolean *)value)[i] ? 1 : 0; break;
    default: return;
    }
    if (!v->is_dirty[type][slot]) {
        v->is_dirty[type][slot] = 1;
        v->dirty[type][v->n_dirty[type]++] = slot;
    }
}

void values_clear_dirty(Values *v) {
    for (int t = 0; t < 3; ++t) {
        for (size_t k = 0; k < v->n_dirty[t]; ++k) v->is_dirty[t][v->dirty[t][k]] = 0;
        v->n_dirty[t] = 0;
    }
}

size_t values_n_dirty(const Values *v) { return v->n_dirty[0] + v->n_dirty[1] + v->n_dirty[2]; }
