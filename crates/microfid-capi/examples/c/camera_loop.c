/* camera_loop.c: connecting a camera to microfid, callback style.
 *
 * Camera SDKs hand each frame to a callback: a pointer to the pixels, width, height, the row
 * stride and a timestamp. This example shows the whole path from such a callback to a
 * displacement stream (the paper's self-calibrated sensor, as `microfid displacement`):
 *
 *     camera --frame callback--> microfid_tracker_process_u16 --> microfid_displacement_measure
 *            --> one JSON line per frame on stdout
 *
 * The "camera" here is a stand-in (fake_camera_run) that plays recorded frames as a 12-bit
 * camera would deliver them: 16-bit buffers holding 0..4095, with padded rows. Replace it with
 * your SDK's acquisition loop and register on_frame as its callback; nothing else changes.
 * (If the SDK calls back on its own thread, keep one tracker per thread or lock around it.)
 *
 * Usage: camera_loop B C A DISTANCE FRAME...
 *   B, C: the fixed reference markers; DISTANCE: their centre-to-centre distance (the
 *   displacement comes out in its unit); A: the moving marker; FRAME...: recorded frames.
 * Output, one JSON line per frame: {"index": i, "timestamp_s": t, "markers_seen": [ids],
 * "displacement": d | null, "missing": [ids, only when some are]}, the fields of
 * `microfid displacement --json`. */

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "microfid.h"

/* ---- What a camera SDK provides (the stand-in) ------------------------------------------- */

typedef void (*frame_callback)(const uint16_t *pixels, uint32_t width, uint32_t height,
                               size_t stride_bytes, double timestamp_s, void *user);

/* Plays `n` frame files as a 12-bit camera at 50 frames per second. Returns 0 on success. */
static int fake_camera_run(char **files, int n, frame_callback callback, void *user) {
    for (int i = 0; i < n; i++) {
        MicrofidImage *img = NULL;
        if (microfid_image_load(files[i], 0, &img) != MICROFID_STATUS_OK) {
            fprintf(stderr, "camera: %s: %s\n", files[i], microfid_last_error_message());
            return 1;
        }
        const uint32_t w = microfid_image_width(img), h = microfid_image_height(img);
        const uint8_t *src = microfid_image_data(img);
        const size_t row = w + 16; /* the SDK pads rows to a multiple of 16 pixels */
        uint16_t *buf = malloc(row * h * sizeof *buf);
        if (!buf) {
            microfid_image_free(img);
            return 1;
        }
        for (uint32_t y = 0; y < h; y++) {
            for (uint32_t x = 0; x < row; x++) {
                /* 8-bit scene level -> 12-bit sensor value (0..4095), padding black */
                uint32_t v = x < w ? src[(size_t)y * w + x] : 0;
                buf[(size_t)y * row + x] = (uint16_t)((v * 4095u + 127u) / 255u);
            }
        }
        callback(buf, w, h, row * sizeof *buf, i / 50.0, user);
        free(buf);
        microfid_image_free(img);
    }
    return 0;
}

/* ---- The application: tracker + displacement sensor behind the callback ------------------ */

struct app {
    MicrofidTracker *tracker;
    MicrofidDisplacement *sensor;
    size_t index;
    int errors;
};

static void on_frame(const uint16_t *pixels, uint32_t width, uint32_t height, size_t stride_bytes,
                     double timestamp_s, void *user) {
    struct app *app = user;
    size_t index = app->index++;
    size_t n = 0;
    /* The buffer is only borrowed during the call: the SDK may reuse it right after. */
    if (microfid_tracker_process_u16(app->tracker, pixels, width, height, stride_bytes, &n) !=
        MICROFID_STATUS_OK) {
        fprintf(stderr, "frame %zu: %s\n", index, microfid_last_error_message());
        app->errors++;
        return;
    }
    MicrofidDisplacementSample s;
    if (microfid_displacement_measure(app->sensor, app->tracker, &s) != MICROFID_STATUS_OK) {
        fprintf(stderr, "frame %zu: %s\n", index, microfid_last_error_message());
        app->errors++;
        return;
    }
    /* The field names of `microfid displacement --json` (cli-contract.md). */
    printf("{\"index\":%zu,\"timestamp_s\":%.6f,\"markers_seen\":[", index, timestamp_s);
    for (size_t i = 0; i < n; i++) {
        MicrofidMarker m;
        if (microfid_tracker_marker(app->tracker, i, &m) == MICROFID_STATUS_OK)
            printf("%s%u", i ? "," : "", (unsigned)m.id);
    }
    printf("],\"displacement\":");
    if (s.valid) {
        printf("%.17g", s.displacement);
    } else {
        printf("null");
    }
    if (s.missing_count > 0) {
        printf(",\"missing\":[");
        for (uint32_t k = 0; k < s.missing_count; k++)
            printf("%s%u", k ? "," : "", (unsigned)s.missing[k]);
        printf("]");
    }
    printf("}\n");
    fflush(stdout);
}

int main(int argc, char **argv) {
    if (argc < 6) {
        fprintf(stderr, "usage: %s B C A DISTANCE FRAME...\n", argv[0]);
        return 2;
    }
    const uint16_t b = (uint16_t)atoi(argv[1]), c = (uint16_t)atoi(argv[2]),
                   a = (uint16_t)atoi(argv[3]);
    const double distance = atof(argv[4]);

    struct app app = {0};
    MicrofidConfig config = microfid_config_default();
    config.bit_depth = 0; /* 0: take the depth from the first frame (here 12), keep it */
    if (microfid_tracker_new(&config, &app.tracker) != MICROFID_STATUS_OK ||
        microfid_displacement_new(b, c, a, distance, &app.sensor) != MICROFID_STATUS_OK) {
        fprintf(stderr, "setup: %s\n", microfid_last_error_message());
        microfid_tracker_free(app.tracker);
        return 1;
    }
    int rc = fake_camera_run(argv + 5, argc - 5, on_frame, &app);
    microfid_displacement_free(app.sensor);
    microfid_tracker_free(app.tracker);
    return rc || app.errors ? 1 : 0;
}
