/* detect.c: the C API's end-to-end test and smallest example.
 *
 * Usage: detect IMAGE...
 *
 * For every image: loads it with the library's frame loader (the CLI's), detects markers on
 * the 8-bit buffer, and prints one JSON line in the format of `microfid detect --json`
 * (cli-contract.md), so the two can be compared. It also checks, and fails (exit 1) if not:
 *   - the 16-bit path: the same frame as a padded 16-bit buffer (v * 257, bit depth 16) gives
 *     exactly the same markers;
 *   - a padded 8-bit stride gives the same markers;
 *   - errors: null pointers, a bad stride, a missing file give their status and a message.
 * Built with -Wall -Werror and run under valgrind by `just capi-test`. */

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "microfid.h"

static int failures = 0;

#define CHECK(cond, ...)                                                                       \
    do {                                                                                       \
        if (!(cond)) {                                                                         \
            fprintf(stderr, "detect.c:%d: check failed: %s: ", __LINE__, #cond);               \
            fprintf(stderr, __VA_ARGS__);                                                      \
            fprintf(stderr, "\n");                                                             \
            failures++;                                                                        \
        }                                                                                      \
    } while (0)

/* The CLI rounds printed coordinates to 4 decimals (1e-4 px); the same rounding here. */
static double round4(double v) { return round(v * 10000.0) / 10000.0; }

static void print_json_string(const char *s) {
    putchar('"');
    for (; *s; s++) {
        if (*s == '"' || *s == '\\') putchar('\\');
        putchar(*s);
    }
    putchar('"');
}

static void print_marker(const MicrofidMarker *m) {
    printf("{\"id\":%u,\"corners\":[", (unsigned)m->id);
    for (int k = 0; k < 4; k++) {
        printf("%s[%.4f,%.4f]", k ? "," : "", round4(m->corners[k][0]), round4(m->corners[k][1]));
    }
    printf("],\"center\":[%.4f,%.4f],\"rotation\":%u,\"confidence\":%.4f,\"polarity\":\"%s\"",
           round4(m->center[0]), round4(m->center[1]), (unsigned)m->rotation, round4(m->confidence),
           m->polarity == MICROFID_POLARITY_BRIGHT ? "bright" : "dark");
    if (m->touching_side >= 0) {
        printf(",\"touching\":{\"side\":%d,\"covered\":%.3f,\"placed_by_inner_edge\":%s}",
               (int)m->touching_side, m->touching_covered,
               m->touching_placed_by_inner_edge ? "true" : "false");
    }
    putchar('}');
}

static int same_marker(const MicrofidMarker *a, const MicrofidMarker *b) {
    /* Field by field: the struct's padding bytes are unspecified (memcmp of the whole struct
     * reads them, which valgrind reports). */
    return (a->id == b->id && a->rotation == b->rotation && a->polarity == b->polarity &&
            a->confidence == b->confidence && a->center[0] == b->center[0] &&
            a->center[1] == b->center[1] && memcmp(a->corners, b->corners, sizeof a->corners) == 0 &&
            a->touching_side == b->touching_side && a->touching_covered == b->touching_covered &&
            a->touching_placed_by_inner_edge == b->touching_placed_by_inner_edge);
}

/* Detects on `image` three ways (8-bit, padded 8-bit, padded 16-bit) and prints the JSON line. */
static int process(const char *path) {
    MicrofidImage *image = NULL;
    MicrofidStatus st = microfid_image_load(path, 0, &image);
    if (st != MICROFID_STATUS_OK) {
        fprintf(stderr, "microfid: %s: %s\n", path, microfid_last_error_message());
        printf("{\"image\":");
        print_json_string(path);
        printf(",\"error\":");
        print_json_string(microfid_last_error_message());
        printf("}\n");
        return 1;
    }
    const uint32_t w = microfid_image_width(image), h = microfid_image_height(image);
    const uint8_t *pixels = microfid_image_data(image);

    MicrofidConfig config = microfid_config_default();
    MicrofidDetector *det = NULL;
    st = microfid_detector_new(&config, &det);
    CHECK(st == MICROFID_STATUS_OK, "detector_new: %s", microfid_last_error_message());
    size_t n = 0;
    st = microfid_detect_u8(det, pixels, w, h, w, &n);
    CHECK(st == MICROFID_STATUS_OK, "detect_u8: %s", microfid_last_error_message());
    CHECK(n == microfid_detector_count(det), "count %zu vs %zu", n, microfid_detector_count(det));

    MicrofidMarker *markers = calloc(n ? n : 1, sizeof *markers);
    printf("{\"image\":");
    print_json_string(path);
    printf(",\"width\":%u,\"height\":%u,\"markers\":[", (unsigned)w, (unsigned)h);
    for (size_t i = 0; i < n; i++) {
        st = microfid_detector_marker(det, i, &markers[i]);
        CHECK(st == MICROFID_STATUS_OK, "marker %zu: %s", i, microfid_last_error_message());
        if (i) putchar(',');
        print_marker(&markers[i]);
    }
    printf("]}\n");
    MicrofidMarker extra;
    CHECK(microfid_detector_marker(det, n, &extra) == MICROFID_STATUS_INVALID_ARGUMENT,
          "index past the end must fail");

    /* The same frame with padded rows (stride = width + 7), 8-bit and 16-bit. */
    const size_t pad = 7, stride8 = w + pad;
    uint8_t *buf8 = malloc(stride8 * h);
    uint16_t *buf16 = malloc((w + pad) * h * sizeof(uint16_t));
    for (uint32_t y = 0; y < h; y++) {
        for (uint32_t x = 0; x < w; x++) {
            uint8_t v = pixels[(size_t)y * w + x];
            buf8[(size_t)y * stride8 + x] = v;
            buf16[(size_t)y * (w + pad) + x] = (uint16_t)(v * 257u); /* full 16-bit range */
        }
        memset(buf8 + (size_t)y * stride8 + w, 0xAB, pad);
        for (size_t x = w; x < w + pad; x++) buf16[(size_t)y * (w + pad) + x] = 0xFFFF;
    }
    MicrofidConfig config16 = microfid_config_default();
    config16.bit_depth = 16;
    MicrofidDetector *det16 = NULL;
    CHECK(microfid_detector_new(&config16, &det16) == MICROFID_STATUS_OK, "detector_new 16");
    size_t n8 = 0, n16 = 0;
    CHECK(microfid_detect_u8(det, buf8, w, h, stride8, &n8) == MICROFID_STATUS_OK, "padded u8: %s",
          microfid_last_error_message());
    CHECK(microfid_detect_u16(det16, buf16, w, h, (w + pad) * sizeof(uint16_t), &n16) ==
              MICROFID_STATUS_OK,
          "u16: %s", microfid_last_error_message());
    CHECK(n8 == n && n16 == n, "marker counts: %zu (8-bit), %zu (padded), %zu (16-bit)", n, n8, n16);
    for (size_t i = 0; i < n && i < n8 && i < n16; i++) {
        MicrofidMarker a, b;
        microfid_detector_marker(det, i, &a);
        microfid_detector_marker(det16, i, &b);
        CHECK(same_marker(&a, &markers[i]), "padded 8-bit marker %zu differs", i);
        CHECK(same_marker(&b, &markers[i]), "16-bit marker %zu differs", i);
    }

    /* Errors: a stride shorter than a row, a null buffer, a null detector. */
    CHECK(microfid_detect_u8(det, buf8, w, h, w - 1, NULL) == MICROFID_STATUS_INVALID_ARGUMENT,
          "short stride");
    CHECK(strstr(microfid_last_error_message(), "stride") != NULL, "message: %s",
          microfid_last_error_message());
    CHECK(microfid_detect_u8(det, NULL, w, h, w, NULL) == MICROFID_STATUS_NULL_POINTER, "null data");
    CHECK(microfid_detect_u8(NULL, buf8, w, h, w, NULL) == MICROFID_STATUS_NULL_POINTER,
          "null detector");
    CHECK(microfid_detector_count(det) == 0, "a failed frame leaves no results");

    free(buf8);
    free(buf16);
    free(markers);
    microfid_detector_free(det16);
    microfid_detector_free(det);
    microfid_image_free(image);
    return 0;
}

int main(int argc, char **argv) {
    if (argc < 2) {
        fprintf(stderr, "usage: %s IMAGE...\n", argv[0]);
        return 2;
    }
    int unreadable = 0;
    for (int i = 1; i < argc; i++) unreadable += process(argv[i]);

    /* Library-wide error paths. */
    MicrofidImage *img = NULL;
    CHECK(microfid_image_load("/nonexistent/frame.png", 0, &img) == MICROFID_STATUS_IO, "missing file");
    CHECK(img == NULL, "no image on failure");
    CHECK(strstr(microfid_last_error_message(), "/nonexistent/frame.png") != NULL, "message: %s",
          microfid_last_error_message());
    CHECK(microfid_image_load(NULL, 0, &img) == MICROFID_STATUS_NULL_POINTER, "null path");
    MicrofidConfig bad = microfid_config_default();
    bad.threshold_block_size = 4; /* must be odd */
    MicrofidDetector *det = NULL;
    CHECK(microfid_detector_new(&bad, &det) == MICROFID_STATUS_INVALID_CONFIG, "even block size");
    CHECK(det == NULL, "no detector on failure");
    microfid_detector_free(NULL);
    microfid_image_free(NULL);

    if (failures) fprintf(stderr, "detect.c: %d check(s) failed\n", failures);
    return failures ? 1 : (unreadable ? 1 : 0);
}
