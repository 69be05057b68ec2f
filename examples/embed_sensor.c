/* An embedding sensor simulator in plain C: load a material fitted by `fitmat fit`, then,
 * frame after frame, ask fitmat for the intensities of the simulator's own ray hits.
 *
 *   embed_sensor MATERIAL_DIR [FRAMES]
 *
 * The "simulator" here casts a fan of rays at a flat sample 1 m away that turns a little
 * each frame; each hit's texture coordinate, incidence angle and range go to
 * fm_material_evaluate, which returns expected power (W) and reading (digits). */
#include <fitmat/fitmat.h>

#include <math.h>
#include <stdio.h>
#include <stdlib.h>

#define HITS 4096

static void log_line(void *user, int level, const char *message) {
    (void)user;
    fprintf(stderr, "fitmat[%d]: %s\n", level, message);
}

static int check(fm_status s, const char *what) {
    if (s == FM_OK) return 0;
    fprintf(stderr, "embed_sensor: %s failed (%d): %s\n", what, (int)s, fm_last_error());
    return 1;
}

int main(int argc, char **argv) {
    if (argc < 2) {
        fprintf(stderr, "usage: embed_sensor MATERIAL_DIR [FRAMES]\n");
        return 2;
    }
    int frames = argc > 2 ? atoi(argv[2]) : 3;
    int major, minor, patch;
    fm_version(&major, &minor, &patch);
    printf("fitmat %d.%d.%d (header %d.%d.%d)\n", major, minor, patch, FM_VERSION_MAJOR, FM_VERSION_MINOR, FM_VERSION_PATCH);

    fm_context_options opts = FM_CONTEXT_OPTIONS_INIT;
    opts.backend = FM_BACKEND_CPU;
    opts.log = log_line;
    fm_context *ctx = NULL;
    fm_material *material = NULL;
    if (check(fm_context_create(&ctx, &opts), "fm_context_create")) return 1;
    if (check(fm_material_load(&material, argv[1]), "fm_material_load")) {
        fm_context_destroy(ctx);
        return 1;
    }

    static float u[HITS], v[HITS], theta[HITS], range[HITS], power[HITS], digits[HITS];
    int status = 0;
    for (int frame = 0; frame < frames && !status; ++frame) {
        /* The simulator's own ray casting: a 64 x 64 fan over the sample, which is
         * turned by 20 degrees more each frame. */
        double turn = 20.0 * frame * 3.14159265358979 / 180.0;
        for (int i = 0; i < HITS; ++i) {
            double a = ((i % 64) - 31.5) / 64.0 * 0.07, b = ((i / 64) - 31.5) / 64.0 * 0.07;
            u[i] = (float)(0.5 + a / 0.08);
            v[i] = (float)(0.5 + b / 0.08);
            theta[i] = (float)(turn * 180.0 / 3.14159265358979 + atan(a) * 180.0 / 3.14159265358979);
            if (theta[i] < 0) theta[i] = -theta[i];
            range[i] = (float)sqrt(1.0 + a * a + b * b);
        }
        status = check(fm_material_evaluate(power, digits, ctx, material, u, v, theta, range, HITS), "fm_material_evaluate");
        if (!status) {
            double mean = 0;
            for (int i = 0; i < HITS; ++i) mean += digits[i];
            printf("frame %d: %d hits, centre %.4g W (%.1f digits), mean %.1f digits\n", frame, HITS, power[HITS / 2 + 32],
                   digits[HITS / 2 + 32], mean / HITS);
        }
    }
    fm_material_destroy(material);
    fm_context_destroy(ctx);
    return status;
}
