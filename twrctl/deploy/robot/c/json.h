/* json.h: a small JSON reader and writer for twrbalance (C89, libc only).

   Numbers keep their text (a config value is written back as it was read) and
   their value (strtod: correctly rounded, as Python's float()). Objects keep
   their keys in file order; a repeated key: the last one counts (as Python's
   json). NaN, Infinity and -Infinity are read as Python reads them. */
#ifndef TWR_JSON_H
#define TWR_JSON_H

#include <stdio.h>

enum { J_NULL, J_FALSE, J_TRUE, J_NUM, J_STR, J_ARR, J_OBJ };

typedef struct JV {
    int type;
    int is_int;          /* a number written without '.', 'e' (Python: int) */
    double num;
    char *str;           /* J_STR: the decoded string; J_NUM: its text */
    int n;               /* J_ARR, J_OBJ: number of items */
    struct JV **items;
    char **keys;         /* J_OBJ */
} JV;

/* The value in text (NUL-terminated), or NULL with a message in err. */
JV *json_parse(const char *text, char *err, size_t errlen);
/* The value of key in an object (the last if repeated), or NULL. */
JV *json_get(const JV *obj, const char *key);
JV *json_new(int type);
JV *json_num(double v);
JV *json_strv(const char *s);
void json_set(JV *obj, const char *key, JV *v);
void json_append(JV *arr, JV *v);
/* Python's json.dumps(v, sort_keys=True) (floats in their shortest repr). */
void json_dump(FILE *out, const JV *v);
void json_dump_str(FILE *out, const char *s);
void json_dump_num(FILE *out, double v);
/* Python's repr of a value in a message ('%r'), written to buf. */
void json_repr(const JV *v, char *buf, size_t len);

#endif
