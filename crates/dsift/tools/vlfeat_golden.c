/*
 * vlfeat_golden.c - writes the VLFeat reference data that rp-dsift's golden
 * test compares against.
 *
 * It generates deterministic "indoor-like" 8-bit grayscale test images
 * (integer-only arithmetic, so the images are identical on every machine),
 * writes them as binary PGM, and runs VLFeat 0.9.21 exactly as InLoc's
 * DensePV calls vl_phow(im, 'sizes', 8, 'step', 4):
 *   vl_imsmooth_f with sigma = size / magnif = 8 / 6,
 *   vl_dsift with step 4, bin size 8, flat window ('Fast'), window size 1.5,
 *   bounds [0, 0, W-1, H-1] (vl_phow's offset floor(1 + 3/2 (8 - 8)) = 1 is
 *   1-based),
 *   then vl_phow's uint8 conversion (uint8) min(512 x, 255) and the zeroing of
 *   descriptors whose frame norm (contrast) is below 0.005.
 *
 * Build and run through tools/make_golden.sh.
 *
 * Output file layout (little-endian), one file per case:
 *   char[8]  magic "RPDSGLD1"
 *   u32      width, height, input_kind (0: v/255, 1: (v - 120) / 50)
 *   u32      num_x, num_y, row_stride (every row_stride-th descriptor kept)
 *   u32      has_float (1: float descriptors min(512 x, 255) follow)
 *   u32      flat_window (1: 'Fast' flat window as vl_phow, 0: Gaussian window)
 *   f64      first frame x, y; last frame x, y (0-based pixels)
 *   f32      contrast[num_x * num_y]           (VLFeat's frame norm)
 *   u8       descr[ceil(N / row_stride)][128]  (after contrast zeroing)
 *   f32      fdescr[ceil(N / row_stride)][128] (only if has_float)
 */
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include <vl/dsift.h>
#include <vl/imopv.h>

#define PHOW_SIZE 8
#define PHOW_STEP 4
#define PHOW_MAGNIF 6.0
#define PHOW_WINDOW_SIZE 1.5
#define PHOW_CONTRAST_THRESHOLD 0.005

/* ------------------------------------------------------------------ */
/* deterministic integer hash noise                                    */

static uint32_t hash3(uint32_t x, uint32_t y, uint32_t seed)
{
  uint32_t h = x * 0x8da6b343u ^ y * 0xd8163841u ^ seed * 0xcb1ab31fu;
  h ^= h >> 15;
  h *= 0x2c1b3c6du;
  h ^= h >> 12;
  h *= 0x297a2d39u;
  h ^= h >> 15;
  return h;
}

static int clamp255(int v) { return v < 0 ? 0 : (v > 255 ? 255 : v); }

/* An indoor-like scene: a back wall with a lighting gradient, a floor with
 * planks, a door, a window, a framed picture with stripes, a table, a
 * ceiling line, a shadowed corner, fine texture and sensor noise.  All
 * coordinates are expressed in 1/1024 of the image size so the same scene
 * renders at any resolution. */
static void make_indoor(uint8_t *im, int w, int h, uint32_t seed)
{
  int x, y;
  int horizon = h * 640 / 1024;     /* wall / floor boundary */
  int ceiling = h * 90 / 1024;      /* ceiling line */
  int corner = w * 180 / 1024;      /* left wall / back wall corner */
  for (y = 0; y < h; ++y) {
    for (x = 0; x < w; ++x) {
      int v;
      if (y < ceiling) {
        v = 215 - (ceiling - y) * 30 / (ceiling + 1);
      } else if (y < horizon) {
        /* back wall, brighter towards the upper right (window light) */
        v = 150 + (x * 50) / w - ((y - ceiling) * 35) / (horizon - ceiling + 1);
        if (x < corner) v -= 40 - (x * 25) / (corner + 1); /* side wall in shade */
        /* fine plaster texture */
        v += (int)(hash3(x / 2, y / 2, seed + 1) % 7) - 3;
      } else {
        /* floor planks: stripes along x with seams and wood grain */
        int plank = (y - horizon) / (h / 40 + 2);
        int seam = ((y - horizon) % (h / 40 + 2)) == 0;
        v = 95 + (int)(hash3(plank, 0, seed + 2) % 30);
        v += (int)((hash3(x / 9, plank, seed + 3) % 9)) - 4;
        v += ((x + plank * 37) / 5) % 3;
        if (seam) v -= 45;
        /* perspective darkening */
        v -= ((h - y) * 20) / (h - horizon + 1);
      }
      /* door on the back wall */
      {
        int dx0 = w * 260 / 1024, dx1 = w * 400 / 1024;
        int dy0 = h * 200 / 1024;
        if (x >= dx0 && x < dx1 && y >= dy0 && y < horizon) {
          v = 70 + ((x - dx0) * 15) / (dx1 - dx0);
          if (x == dx0 || x == dx1 - 1 || y == dy0) v = 30;
          /* panels */
          if ((x - dx0) > 8 && (dx1 - x) > 8 && ((y - dy0) % 60) < 3) v -= 20;
          /* handle */
          if (x > dx1 - 16 && x < dx1 - 10 && y > (dy0 + horizon) / 2 - 3 &&
              y < (dy0 + horizon) / 2 + 3)
            v = 200;
        }
      }
      /* window with bright sky and a cross bar */
      {
        int wx0 = w * 600 / 1024, wx1 = w * 900 / 1024;
        int wy0 = h * 170 / 1024, wy1 = h * 470 / 1024;
        if (x >= wx0 && x < wx1 && y >= wy0 && y < wy1) {
          int cx = (wx0 + wx1) / 2, cy = (wy0 + wy1) / 2;
          v = 235 - ((y - wy0) * 25) / (wy1 - wy0);
          if (abs(x - cx) < 3 || abs(y - cy) < 3) v = 60;
          if (x - wx0 < 4 || wx1 - x <= 4 || y - wy0 < 4 || wy1 - y <= 4) v = 45;
        }
      }
      /* framed picture with diagonal stripes on the left wall area */
      {
        int px0 = w * 60 / 1024, px1 = w * 150 / 1024;
        int py0 = h * 250 / 1024, py1 = h * 380 / 1024;
        if (x >= px0 && x < px1 && y >= py0 && y < py1) {
          v = (((x + y) / 4) % 2) ? 180 : 90;
          if (x - px0 < 3 || px1 - x <= 3 || y - py0 < 3 || py1 - y <= 3) v = 25;
        }
      }
      /* table: top slab and two legs, on the floor in front */
      {
        int tx0 = w * 450 / 1024, tx1 = w * 800 / 1024;
        int ty0 = h * 700 / 1024, ty1 = h * 730 / 1024, ty2 = h * 900 / 1024;
        if (x >= tx0 && x < tx1 && y >= ty0 && y < ty1) v = 55 + ((x - tx0) * 40) / (tx1 - tx0);
        if (y >= ty1 && y < ty2 &&
            ((x >= tx0 + 6 && x < tx0 + 16) || (x >= tx1 - 16 && x < tx1 - 6)))
          v = 40;
      }
      /* a round lamp shade (integer disc) */
      {
        int cx = w * 950 / 1024, cy = h * 560 / 1024, r = w * 45 / 1024;
        int ddx = x - cx, ddy = y - cy;
        if (ddx * ddx + ddy * ddy < r * r) v = 225 - (ddy * 30) / (r + 1);
      }
      /* sensor noise */
      v += (int)(hash3(x, y, seed) % 9) - 4;
      im[y * w + x] = (uint8_t)clamp255(v);
    }
  }
}

static int write_pgm(const char *path, const uint8_t *im, int w, int h)
{
  FILE *f = fopen(path, "wb");
  if (!f) return -1;
  fprintf(f, "P5\n%d %d\n255\n", w, h);
  fwrite(im, 1, (size_t)w * h, f);
  fclose(f);
  return 0;
}

static void put_u32(FILE *f, uint32_t v) { fwrite(&v, 4, 1, f); }
static void put_f64(FILE *f, double v) { fwrite(&v, 8, 1, f); }

static int run_case(const char *outdir, const char *name, const uint8_t *im8,
                    int w, int h, int input_kind, int row_stride, int has_float,
                    int flat_window)
{
  char path[4096];
  int i, k, n, b;
  float *im = malloc(sizeof(float) * w * h);
  float *smoothed = malloc(sizeof(float) * w * h);
  VlDsiftFilter *dsift;
  VlDsiftKeypoint const *frames;
  float const *descrs;
  int nx, ny;
  FILE *f;

  for (i = 0; i < w * h; ++i) {
    if (input_kind == 0) im[i] = (float)im8[i] / 255.0f;
    else im[i] = ((float)im8[i] - 120.0f) / 50.0f;
  }

  vl_imsmooth_f(smoothed, w, im, w, h, w, PHOW_SIZE / PHOW_MAGNIF,
                PHOW_SIZE / PHOW_MAGNIF);

  dsift = vl_dsift_new_basic(w, h, PHOW_STEP, PHOW_SIZE);
  vl_dsift_set_bounds(dsift, 0, 0, w - 1, h - 1);
  vl_dsift_set_flat_window(dsift, flat_window);
  vl_dsift_set_window_size(dsift, PHOW_WINDOW_SIZE);
  vl_dsift_process(dsift, smoothed);

  n = vl_dsift_get_keypoint_num(dsift);
  frames = vl_dsift_get_keypoints(dsift);
  descrs = vl_dsift_get_descriptors(dsift);
  {
    int bx0, by0, bx1, by1;
    vl_dsift_get_bounds(dsift, &bx0, &by0, &bx1, &by1);
    nx = (bx1 - bx0 - 3 * PHOW_SIZE) / PHOW_STEP + 1;
    ny = (by1 - by0 - 3 * PHOW_SIZE) / PHOW_STEP + 1;
  }
  if (nx * ny != n) {
    fprintf(stderr, "unexpected grid %dx%d vs %d frames\n", nx, ny, n);
    return -1;
  }

  snprintf(path, sizeof(path), "%s/%s.golden", outdir, name);
  f = fopen(path, "wb");
  if (!f) return -1;
  fwrite("RPDSGLD1", 1, 8, f);
  put_u32(f, w); put_u32(f, h); put_u32(f, input_kind);
  put_u32(f, nx); put_u32(f, ny); put_u32(f, row_stride); put_u32(f, has_float);
  put_u32(f, flat_window);
  put_f64(f, frames[0].x); put_f64(f, frames[0].y);
  put_f64(f, frames[n - 1].x); put_f64(f, frames[n - 1].y);
  for (k = 0; k < n; ++k) {
    float c = (float)frames[k].norm;
    fwrite(&c, 4, 1, f);
  }
  for (k = 0; k < n; k += row_stride) {
    int zero = frames[k].norm < PHOW_CONTRAST_THRESHOLD;
    for (b = 0; b < 128; ++b) {
      float x = 512.0F * descrs[128 * k + b];
      uint8_t q = (uint8_t)(x < 255.0F ? x : 255.0F);
      if (zero) q = 0;
      fwrite(&q, 1, 1, f);
    }
  }
  if (has_float) {
    for (k = 0; k < n; k += row_stride) {
      int zero = frames[k].norm < PHOW_CONTRAST_THRESHOLD;
      for (b = 0; b < 128; ++b) {
        float x = 512.0F * descrs[128 * k + b];
        x = x < 255.0F ? x : 255.0F;
        if (zero) x = 0.0F;
        fwrite(&x, 4, 1, f);
      }
    }
  }
  fclose(f);
  printf("%s: %dx%d input_kind=%d flat=%d grid %dx%d (%d descriptors), first centre (%g, %g)\n",
         name, w, h, input_kind, flat_window, nx, ny, n, frames[0].x, frames[0].y);
  vl_dsift_delete(dsift);
  free(im);
  free(smoothed);
  return 0;
}

int main(int argc, char **argv)
{
  const char *outdir = argc > 1 ? argv[1] : ".";
  char path[4096];
  uint8_t *big = malloc(504 * 378);
  uint8_t *odd = malloc(131 * 97);
  make_indoor(big, 504, 378, 7);
  make_indoor(odd, 131, 97, 11);
  snprintf(path, sizeof(path), "%s/indoor_504x378.pgm", outdir);
  if (write_pgm(path, big, 504, 378)) return 1;
  snprintf(path, sizeof(path), "%s/indoor_131x97.pgm", outdir);
  if (write_pgm(path, odd, 131, 97)) return 1;

  if (run_case(outdir, "indoor_504x378_unit", big, 504, 378, 0, 5, 0, 1)) return 1;
  if (run_case(outdir, "indoor_504x378_zscore", big, 504, 378, 1, 5, 0, 1)) return 1;
  if (run_case(outdir, "indoor_131x97_unit", odd, 131, 97, 0, 1, 1, 1)) return 1;
  if (run_case(outdir, "indoor_131x97_unit_gauss", odd, 131, 97, 0, 1, 0, 0)) return 1;
  if (run_case(outdir, "indoor_131x97_zscore", odd, 131, 97, 1, 1, 0, 1)) return 1;
  free(big);
  free(odd);
  return 0;
}
