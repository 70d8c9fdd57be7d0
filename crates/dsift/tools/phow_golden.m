% phow_golden.m - writes the vl_phow reference fixtures rp-dsift's tests/phow_golden.rs reads.
%
% Run through tools/make_golden_phow.sh (Octave with VLFeat's toolbox on its path):
%   octave-cli -q --eval "phow_golden('<tests/data>')"
%
% For each case it builds a single-precision image I (I(y, x), y down, x right), calls
%   [f, d] = vl_phow(I, 'sizes', 8, 'step', 4)
% exactly as InLoc's DensePV does (two cases add an option: 'fast', false for the Gaussian
% window, 'floatdescriptors', true), and writes one little-endian file <case>.phow:
%   char[8]  'RPPHOW01'
%   u32      width, height
%   u32      input_kind: 0 = pgm / 255, 1 = (pgm - 120) / 50 (both in single precision,
%            recomputed by the test), 2 = the single image follows
%   u32      options: bit 0 = 'fast', false; bit 1 = 'floatdescriptors', true
%   f32      image[height][width], row-major (only for input_kind 2)
%   u32      num_frames K (vl_phow's order: y varies fastest)
%   u32      stride: descriptors of frames 1, 1 + stride, 1 + 2 stride, ... are stored
%   u16      frame[K][2]: vl_phow's (x, y) minus 1 (0-based pixel centres)
%   f32      contrast[K]: vl_phow's frame row 3 (the dsift frame norm, a float value)
%   u8       descr[ceil(K / stride)][128]: vl_phow's uint8 descriptors, in its own bin order
%            (f32 instead with 'floatdescriptors')
function phow_golden(out_dir)
  cases = {
    % name                      pgm                   input   stride  options
    'indoor_504x378_unit',      'indoor_504x378.pgm', 0,      1,      0
    'indoor_504x378_affine',    'indoor_504x378.pgm', 1,      8,      0
    'indoor_131x97_unit',       'indoor_131x97.pgm',  0,      1,      0
    'indoor_131x97_masked',     'indoor_131x97.pgm',  2,      1,      0
    'indoor_131x97_unit_gauss', 'indoor_131x97.pgm',  0,      1,      1
    'indoor_131x97_masked_float', 'indoor_131x97.pgm',  2,    4,      2
  };
  for c = 1:rows(cases)
    [name, pgm, kind, stride, options] = cases{c, :};
    P = read_pgm(fullfile(out_dir, pgm));
    switch kind
      case 0
        I = single(P) / single(255);
      case 1
        I = (single(P) - single(120)) / single(50);
      case 2
        I = single(masked_normalisation(double(P), test_mask(size(P))));
    end
    extra = {};
    if bitand(options, 1), extra(end + (1:2)) = {'fast', false}; end
    if bitand(options, 2), extra(end + (1:2)) = {'floatdescriptors', true}; end
    [f, d] = vl_phow(I, 'sizes', 8, 'step', 4, extra{:});
    write_case(fullfile(out_dir, [name '.phow']), I, kind, options, f, d, stride);
    printf('%s: %d x %d, %d frames, min %g, max %g, %d non-zero descriptor entries\n', name, ...
           columns(I), rows(I), columns(f), min(I(:)), max(I(:)), nnz(d));
  end
end

function P = read_pgm(path)
  fid = fopen(path, 'rb');
  bytes = fread(fid, Inf, 'uint8=>uint8')';
  fclose(fid);
  % Header: four whitespace-separated fields (P5, width, height, maxval), one whitespace byte.
  pos = 1; fields = {};
  while numel(fields) < 4
    while isspace(char(bytes(pos))), pos++; end
    start = pos;
    while ~isspace(char(bytes(pos))), pos++; end
    fields{end + 1} = char(bytes(start:pos - 1));
  end
  assert(strcmp(fields{1}, 'P5') && strcmp(fields{4}, '255'));
  w = str2double(fields{2}); h = str2double(fields{3});
  P = reshape(bytes(pos + 1:pos + w * h), w, h)';
end

% A mask with holes and a ragged edge: an off-centre ellipse minus a rectangle and a disc,
% plus a band along the bottom rows.
function M = test_mask(sz)
  [X, Y] = meshgrid(0:sz(2) - 1, 0:sz(1) - 1);
  ellipse = ((X - 0.45 * sz(2)) / (0.42 * sz(2))).^2 + ((Y - 0.5 * sz(1)) / (0.45 * sz(1))).^2 <= 1;
  rect = X >= 0.55 * sz(2) & X < 0.7 * sz(2) & Y >= 0.2 * sz(1) & Y < 0.45 * sz(1);
  disc = (X - 0.3 * sz(2)).^2 + (Y - 0.65 * sz(1)).^2 <= (0.08 * sz(2))^2;
  band = Y >= sz(1) - 8 & mod(X, 11) < 7;
  M = (ellipse & ~rect & ~disc) | band;
end

% InLoc's image normalisation: centre on the mean of the mask pixels, zero everything outside
% the mask, divide by the (N - 1) standard deviation of the centred mask pixels; in double.
function J = masked_normalisation(I, M)
  J = I - mean(I(M));
  J(~M) = 0;
  J = J / std(J(M));
end

function write_case(path, I, kind, options, f, d, stride)
  xy = f(1:2, :) - 1;
  assert(all(xy(:) == round(xy(:))) && all(xy(:) >= 0) && all(xy(:) < 65536));
  contrast = f(3, :);
  assert(all(double(single(contrast)) == contrast));
  keep = 1:stride:columns(f);
  fid = fopen(path, 'wb', 'ieee-le');
  fwrite(fid, 'RPPHOW01', 'char*1');
  fwrite(fid, [columns(I), rows(I), kind, options], 'uint32');
  if kind == 2
    fwrite(fid, I', 'single');   % transposed: row-major
  end
  fwrite(fid, [columns(f), stride], 'uint32');
  fwrite(fid, xy, 'uint16');     % column by column: x1 y1 x2 y2 ...
  fwrite(fid, contrast, 'single');
  if bitand(options, 2)
    assert(isa(d, 'single'));
    fwrite(fid, d(:, keep), 'single');
  else
    assert(isa(d, 'uint8'));
    fwrite(fid, d(:, keep), 'uint8');
  end
  fclose(fid);
end
