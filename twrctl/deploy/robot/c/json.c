/* json.c: see json.h. */
#define _GNU_SOURCE
#include <ctype.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "json.h"

typedef struct {
    const char *s;
    const char *p;
    char *err;
    size_t errlen;
    int failed;
} Parser;

static void *xmalloc(size_t n)
{
    void *p = malloc(n ? n : 1);
    if (p == NULL) {
        fputs("twrbalance: out of memory\n", stderr);
        exit(1);
    }
    return p;
}

static char *xstrdup(const char *s)
{
    char *d = (char *)xmalloc(strlen(s) + 1);
    strcpy(d, s);
    return d;
}

static void fail(Parser *ps, const char *what)
{
    const char *q;
    int line = 1, col = 1;
    if (ps->failed)
        return;
    for (q = ps->s; q < ps->p; q++) {
        if (*q == '\n') {
            line++;
            col = 1;
        } else {
            col++;
        }
    }
    sprintf(ps->err, "%.200s: line %d column %d (char %ld)", what, line, col,
            (long)(ps->p - ps->s));
    ps->failed = 1;
}

JV *json_new(int type)
{
    JV *v = (JV *)xmalloc(sizeof(JV));
    memset(v, 0, sizeof(JV));
    v->type = type;
    return v;
}

static void skip_ws(Parser *ps)
{
    while (*ps->p == ' ' || *ps->p == '\t' || *ps->p == '\n' || *ps->p == '\r')
        ps->p++;
}

static void push(JV *v, JV *item, char *key)
{
    if ((v->n & (v->n - 1)) == 0) { /* grow at powers of two */
        int cap = v->n ? 2 * v->n : 1;
        JV **items = (JV **)xmalloc(sizeof(JV *) * cap);
        char **keys = (char **)xmalloc(sizeof(char *) * cap);
        if (v->n) {
            memcpy(items, v->items, sizeof(JV *) * v->n);
            memcpy(keys, v->keys, sizeof(char *) * v->n);
            free(v->items);
            free(v->keys);
        }
        v->items = items;
        v->keys = keys;
    }
    v->items[v->n] = item;
    v->keys[v->n] = key;
    v->n++;
}

static void put_utf8(char **o, unsigned long c)
{
    unsigned char *u = (unsigned char *)*o;
    if (c < 0x80) {
        *u++ = (unsigned char)c;
    } else if (c < 0x800) {
        *u++ = (unsigned char)(0xC0 | (c >> 6));
        *u++ = (unsigned char)(0x80 | (c & 0x3F));
    } else if (c < 0x10000) {
        *u++ = (unsigned char)(0xE0 | (c >> 12));
        *u++ = (unsigned char)(0x80 | ((c >> 6) & 0x3F));
        *u++ = (unsigned char)(0x80 | (c & 0x3F));
    } else {
        *u++ = (unsigned char)(0xF0 | (c >> 18));
        *u++ = (unsigned char)(0x80 | ((c >> 12) & 0x3F));
        *u++ = (unsigned char)(0x80 | ((c >> 6) & 0x3F));
        *u++ = (unsigned char)(0x80 | (c & 0x3F));
    }
    *o = (char *)u;
}

static int hex4(const char *p, unsigned long *out)
{
    int k;
    unsigned long c = 0;
    for (k = 0; k < 4; k++) {
        int h = p[k];
        c <<= 4;
        if (h >= '0' && h <= '9')
            c |= (unsigned long)(h - '0');
        else if (h >= 'a' && h <= 'f')
            c |= (unsigned long)(h - 'a' + 10);
        else if (h >= 'A' && h <= 'F')
            c |= (unsigned long)(h - 'A' + 10);
        else
            return 0;
    }
    *out = c;
    return 1;
}

static char *parse_string(Parser *ps)
{
    const char *p = ps->p + 1;
    char *buf, *o;
    size_t n = 0;
    while (p[n] && p[n] != '"') { /* an upper bound of the decoded length */
        if (p[n] == '\\' && p[n + 1])
            n++;
        n++;
    }
    buf = o = (char *)xmalloc(n + 1);
    while (*p != '"') {
        unsigned char c = (unsigned char)*p;
        if (c == 0) {
            ps->p = p;
            fail(ps, "Unterminated string starting at");
            free(buf);
            return NULL;
        }
        if (c < 0x20) {
            ps->p = p;
            fail(ps, "Invalid control character at");
            free(buf);
            return NULL;
        }
        if (c != '\\') {
            *o++ = (char)c;
            p++;
            continue;
        }
        p++;
        switch (*p) {
        case '"': *o++ = '"'; break;
        case '\\': *o++ = '\\'; break;
        case '/': *o++ = '/'; break;
        case 'b': *o++ = '\b'; break;
        case 'f': *o++ = '\f'; break;
        case 'n': *o++ = '\n'; break;
        case 'r': *o++ = '\r'; break;
        case 't': *o++ = '\t'; break;
        case 'u': {
            unsigned long cp, lo;
            if (!hex4(p + 1, &cp)) {
                ps->p = p;
                fail(ps, "Invalid \\uXXXX escape");
                free(buf);
                return NULL;
            }
            p += 4;
            if (cp >= 0xD800 && cp < 0xDC00 && p[1] == '\\' && p[2] == 'u'
                && hex4(p + 3, &lo) && lo >= 0xDC00 && lo < 0xE000) {
                cp = 0x10000 + ((cp - 0xD800) << 10) + (lo - 0xDC00);
                p += 6;
            }
            put_utf8(&o, cp);
            break;
        }
        default:
            ps->p = p;
            fail(ps, "Invalid \\escape");
            free(buf);
            return NULL;
        }
        p++;
    }
    *o = 0;
    ps->p = p + 1;
    return buf;
}

static JV *parse_value(Parser *ps, int depth);

/* After an object's or an array's item: 0 at ',' (another item follows), 1 at the
 * closing character, -1 (the error set) at anything else. */
static int after_item(Parser *ps, char close)
{
    skip_ws(ps);
    if (*ps->p == ',') {
        ps->p++;
        return 0;
    }
    if (*ps->p == close) {
        ps->p++;
        return 1;
    }
    fail(ps, "Expecting ',' delimiter");
    return -1;
}


static JV *parse_number(Parser *ps)
{
    const char *p = ps->p, *start = p;
    JV *v;
    char *end;
    int is_int = 1;
    if (*p == '-')
        p++;
    if (strncmp(p, "Infinity", 8) == 0) {
        v = json_new(J_NUM);
        v->num = start[0] == '-' ? -HUGE_VAL : HUGE_VAL;
        p += 8;
        v->str = (char *)xmalloc((size_t)(p - start) + 1);
        memcpy(v->str, start, (size_t)(p - start));
        v->str[p - start] = 0;
        ps->p = p;
        return v;
    }
    if (*p == '0') {
        p++;
    } else if (*p >= '1' && *p <= '9') {
        while (isdigit((unsigned char)*p))
            p++;
    } else {
        fail(ps, "Expecting value");
        return NULL;
    }
    if (*p == '.' && isdigit((unsigned char)p[1])) {
        is_int = 0;
        p++;
        while (isdigit((unsigned char)*p))
            p++;
    }
    if ((*p == 'e' || *p == 'E')
        && (isdigit((unsigned char)p[1])
            || ((p[1] == '+' || p[1] == '-') && isdigit((unsigned char)p[2])))) {
        is_int = 0;
        p += 2;
        while (isdigit((unsigned char)*p))
            p++;
    }
    v = json_new(J_NUM);
    v->is_int = is_int;
    v->str = (char *)xmalloc((size_t)(p - start) + 1);
    memcpy(v->str, start, (size_t)(p - start));
    v->str[p - start] = 0;
    v->num = strtod(v->str, &end);
    ps->p = p;
    return v;
}

static JV *parse_value(Parser *ps, int depth)
{
    JV *v;
    skip_ws(ps);
    if (depth > 64) {
        fail(ps, "nested too deeply");
        return NULL;
    }
    switch (*ps->p) {
    case '{':
        v = json_new(J_OBJ);
        ps->p++;
        skip_ws(ps);
        if (*ps->p == '}') {
            ps->p++;
            return v;
        }
        for (;;) {
            char *key;
            JV *item;
            skip_ws(ps);
            if (*ps->p != '"') {
                fail(ps, "Expecting property name enclosed in double quotes");
                return NULL;
            }
            key = parse_string(ps);
            if (key == NULL)
                return NULL;
            skip_ws(ps);
            if (*ps->p != ':') {
                fail(ps, "Expecting ':' delimiter");
                return NULL;
            }
            ps->p++;
            item = parse_value(ps, depth + 1);
            if (item == NULL)
                return NULL;
            push(v, item, key);
            switch (after_item(ps, '}')) {
            case 0: continue;
            case 1: return v;
            default: return NULL;
            }
        }
    case '[':
        v = json_new(J_ARR);
        ps->p++;
        skip_ws(ps);
        if (*ps->p == ']') {
            ps->p++;
            return v;
        }
        for (;;) {
            JV *item = parse_value(ps, depth + 1);
            if (item == NULL)
                return NULL;
            push(v, item, NULL);
            switch (after_item(ps, ']')) {
            case 0: continue;
            case 1: return v;
            default: return NULL;
            }
        }
    case '"':
        v = json_new(J_STR);
        v->str = parse_string(ps);
        return v->str ? v : NULL;
    case 't':
        if (strncmp(ps->p, "true", 4) == 0) {
            ps->p += 4;
            return json_new(J_TRUE);
        }
        break;
    case 'f':
        if (strncmp(ps->p, "false", 5) == 0) {
            ps->p += 5;
            return json_new(J_FALSE);
        }
        break;
    case 'n':
        if (strncmp(ps->p, "null", 4) == 0) {
            ps->p += 4;
            return json_new(J_NULL);
        }
        break;
    case 'N':
        if (strncmp(ps->p, "NaN", 3) == 0) {
            ps->p += 3;
            v = json_new(J_NUM);
            v->num = strtod("nan", NULL);
            v->str = xstrdup("NaN");
            return v;
        }
        break;
    default:
        if (*ps->p == '-' || isdigit((unsigned char)*ps->p) || *ps->p == 'I')
            return parse_number(ps);
    }
    fail(ps, "Expecting value");
    return NULL;
}

JV *json_parse(const char *text, char *err, size_t errlen)
{
    Parser ps;
    JV *v;
    char buf[512];
    ps.s = ps.p = text;
    ps.err = buf;
    ps.errlen = sizeof buf;
    ps.failed = 0;
    buf[0] = 0;
    v = parse_value(&ps, 0);
    if (v != NULL) {
        skip_ws(&ps);
        if (*ps.p != 0) {
            fail(&ps, "Extra data");
            v = NULL;
        }
    }
    if (v == NULL) {
        strncpy(err, buf, errlen - 1);
        err[errlen - 1] = 0;
    }
    return v;
}

JV *json_get(const JV *obj, const char *key)
{
    int k;
    if (obj == NULL || obj->type != J_OBJ)
        return NULL;
    for (k = obj->n - 1; k >= 0; k--)
        if (strcmp(obj->keys[k], key) == 0)
            return obj->items[k];
    return NULL;
}

JV *json_num(double v)
{
    JV *j = json_new(J_NUM);
    j->num = v;
    return j;
}

JV *json_strv(const char *s)
{
    JV *j = json_new(J_STR);
    j->str = xstrdup(s);
    return j;
}

void json_set(JV *obj, const char *key, JV *v)
{
    int k;
    for (k = 0; k < obj->n; k++) {
        if (strcmp(obj->keys[k], key) == 0) {
            obj->items[k] = v;
            return;
        }
    }
    push(obj, v, xstrdup(key));
}

void json_append(JV *arr, JV *v)
{
    push(arr, v, NULL);
}

/* Python's float repr: the shortest text that reads back to v ('1.0', '1e-05', '1e+16'). */
static void repr_double(double v, char *buf)
{
    int prec;
    char *e;
    if (v != v) {
        strcpy(buf, "NaN");
        return;
    }
    if (v > 1.7976931348623157e308 || v < -1.7976931348623157e308) {
        strcpy(buf, v > 0 ? "Infinity" : "-Infinity");
        return;
    }
    for (prec = 1; prec <= 17; prec++) {
        sprintf(buf, "%.*e", prec - 1, v);
        if (strtod(buf, NULL) == v)
            break;
    }
    {
        /* digits and exponent, then Python's layout: fixed for -4 <= exp < 16 */
        char digits[32];
        int nd = 0, exp10, neg = buf[0] == '-';
        char *p = buf + neg;
        for (; *p && *p != 'e'; p++)
            if (*p != '.')
                digits[nd++] = *p;
        digits[nd] = 0;
        exp10 = atoi(p + 1);
        while (nd > 1 && digits[nd - 1] == '0')
            digits[--nd] = 0;
        e = buf;
        if (neg)
            *e++ = '-';
        if (exp10 >= -4 && exp10 < 16) {
            if (exp10 < 0) {
                int k;
                *e++ = '0';
                *e++ = '.';
                for (k = -1; k > exp10; k--)
                    *e++ = '0';
                strcpy(e, digits);
            } else {
                int k;
                for (k = 0; k <= exp10; k++)
                    *e++ = k < nd ? digits[k] : '0';
                *e++ = '.';
                if (nd > exp10 + 1) {
                    strcpy(e, digits + exp10 + 1);
                } else {
                    *e++ = '0';
                    *e = 0;
                }
            }
        } else {
            *e++ = digits[0];
            if (nd > 1) {
                *e++ = '.';
                strcpy(e, digits + 1);
                e += nd - 1;
            }
            sprintf(e, "e%c%02d", exp10 < 0 ? '-' : '+', exp10 < 0 ? -exp10 : exp10);
        }
    }
}

void json_dump_num(FILE *out, double v)
{
    char buf[64];
    repr_double(v, buf);
    fputs(buf, out);
}

void json_dump_str(FILE *out, const char *s)
{
    const unsigned char *p = (const unsigned char *)s;
    fputc('"', out);
    for (; *p; p++) {
        switch (*p) {
        case '"': fputs("\\\"", out); break;
        case '\\': fputs("\\\\", out); break;
        case '\n': fputs("\\n", out); break;
        case '\r': fputs("\\r", out); break;
        case '\t': fputs("\\t", out); break;
        case '\b': fputs("\\b", out); break;
        case '\f': fputs("\\f", out); break;
        default:
            if (*p < 0x20)
                fprintf(out, "\\u%04x", *p);
            else
                fputc(*p, out);
        }
    }
    fputc('"', out);
}

static int cmp_keys(const void *a, const void *b)
{
    return strcmp(**(char *const *const *)a, **(char *const *const *)b);
}

void json_dump(FILE *out, const JV *v)
{
    int k;
    if (v == NULL) {
        fputs("null", out);
        return;
    }
    switch (v->type) {
    case J_NULL: fputs("null", out); break;
    case J_TRUE: fputs("true", out); break;
    case J_FALSE: fputs("false", out); break;
    case J_NUM:
        if (v->str != NULL && (v->is_int || v->str[0] == 'N' || strchr(v->str, 'I')))
            fputs(v->str, out);
        else
            json_dump_num(out, v->num);
        break;
    case J_STR: json_dump_str(out, v->str); break;
    case J_ARR:
        fputc('[', out);
        for (k = 0; k < v->n; k++) {
            if (k)
                fputs(", ", out);
            json_dump(out, v->items[k]);
        }
        fputc(']', out);
        break;
    case J_OBJ: {
        /* sorted keys; a repeated key once (its last value) */
        char ***order = (char ***)xmalloc(sizeof(char **) * (v->n ? v->n : 1));
        int m = 0, first = 1;
        for (k = 0; k < v->n; k++)
            order[m++] = &v->keys[k];
        qsort(order, (size_t)m, sizeof(char **), cmp_keys);
        fputc('{', out);
        for (k = 0; k < m; k++) {
            if (k + 1 < m && strcmp(*order[k], *order[k + 1]) == 0)
                continue;
            if (!first)
                fputs(", ", out);
            first = 0;
            json_dump_str(out, *order[k]);
            fputs(": ", out);
            json_dump(out, json_get(v, *order[k]));
        }
        fputc('}', out);
        free(order);
        break;
    }
    }
}

void json_repr(const JV *v, char *buf, size_t len)
{
    if (v == NULL || v->type == J_NULL) {
        strncpy(buf, "None", len);
    } else if (v->type == J_TRUE) {
        strncpy(buf, "True", len);
    } else if (v->type == J_FALSE) {
        strncpy(buf, "False", len);
    } else if (v->type == J_NUM) {
        if (v->is_int && v->str != NULL)
            strncpy(buf, v->str, len);
        else if (v->num != v->num)
            strncpy(buf, "nan", len);
        else if (v->num > 1.7976931348623157e308 || v->num < -1.7976931348623157e308)
            strncpy(buf, v->num > 0 ? "inf" : "-inf", len);
        else
            repr_double(v->num, buf);
    } else if (v->type == J_STR) {
        size_t n = strlen(v->str);
        if (n + 3 > len)
            n = len - 3;
        buf[0] = '\'';
        memcpy(buf + 1, v->str, n);
        buf[n + 1] = '\'';
        buf[n + 2] = 0;
    } else {
        strncpy(buf, v->type == J_ARR ? "[...]" : "{...}", len);
    }
    buf[len - 1] = 0;
}
