% densepv.m: InLoc's own DensePV (its top-level script ht_top10_densePV_localization.m and the
% functions it calls, unmodified) run on a dataset in the InLoc layout, with the scores written
% out for rightplace's reference fixtures.
%
% Called by run_densepv.sh, which sets these variables first:
%   inloc_demo  folder of an InLoc_demo checkout (its code is only read from there)
%   data_dir    the dataset root (database/, query/iphone7/)
%   imglist     the DensePE ImgList .mat the reference reads (variable ImgList)
%   out_dir     where the reference's outputs go (outputs/synthesized/...)
%   scores_csv  the per-candidate scores written for the fixture
%   shim_dir    folder with stand-ins for functions InLoc_demo calls but does not ship
%   dump_dir    '' or a folder for the images each candidate was scored on (PNG)
%
% The only things this driver supplies are what InLoc_demo's own setup would: its params
% struct (setup_project_ht_WUSTL.m's fields, pointed at this dataset) and the ImgList the
% previous step (DensePE) would have left in the workspace.

pkg load image
addpath(fullfile(inloc_demo, 'functions', 'wustl_function'));
addpath(fullfile(inloc_demo, 'functions', 'utils'));
addpath(shim_dir);

params = inloc_params(data_dir);
params.output.dir = out_dir;
params.output.synth.dir = fullfile(params.output.dir, 'synthesized');
params.output.synth.matformat = '.synth.mat';

loaded = load(imglist, 'ImgList');
ImgList_densePE = loaded.ImgList;

% setup_project_ht_WUSTL.m sets fl = 4032 * 28 / 36 for the 4032-pixel-wide iPhone 7 photos;
% the same convention (focal = width * 28/36) for the photos of this dataset.
first_query = imfinfo(fullfile(params.data.dir, params.data.q.dir, ImgList_densePE(1).queryname));
params.data.q.fl = first_query.Width * 28 / 36;
for ii = 1:numel(ImgList_densePE)
  info = imfinfo(fullfile(params.data.dir, params.data.q.dir, ImgList_densePE(ii).queryname));
  if info.Width ~= first_query.Width
    error('densepv: %s is %d pixels wide, %s %d: one focal length cannot serve both', ...
          ImgList_densePE(ii).queryname, info.Width, ImgList_densePE(1).queryname, first_query.Width);
  end
end

% InLoc's step 3 as ht_top10_densePV_localization.m runs it: the candidates grouped by scan,
% each scan loaded once and moved to the floor frame with its P_after, parfor_densePV (InLoc's,
% unmodified) on every candidate of it. The loop is this driver's rather than the script's own
% because InLoc's renderer (ht_Points2Persp) stops with an error for a candidate from which no
% scan point is visible; such a candidate is recorded here (status "no_point") and the run goes
% on. Likewise for a candidate whose visible points cover no descriptor centre (status
% "no_frame").
entries = {};
for ii = 1:numel(ImgList_densePE)
  for jj = 1:numel(ImgList_densePE(ii).topNname)
    db = ImgList_densePE(ii).topNname{jj};
    floor_id = strsplit(db, '/'){1};
    info = parse_WUSTL_cutoutname(db);
    scan = fullfile(floor_id, [info.scene_id, '_scan_', info.scan_id, params.data.db.scan.matformat]);
    trans = fullfile(floor_id, 'transformations', [info.scene_id, '_trans_', info.scan_id, '.txt']);
    entries(end+1, :) = {scan, trans, ImgList_densePE(ii).queryname, db, ImgList_densePE(ii).P{jj}};
  end
end
status = containers.Map();
[scans, ~, which_scan] = unique(entries(:, 1));
for s = 1:numel(scans)
  rows = find(which_scan == s);
  loaded = load(fullfile(params.data.dir, params.data.db.scan.dir, scans{s}), 'A');
  A = loaded.A;
  [~, P_after] = load_WUSTL_transformation(fullfile(params.data.dir, params.data.db.trans.dir, entries{rows(1), 2}));
  RGB = [A{5}, A{6}, A{7}]';
  XYZ = [A{1}, A{2}, A{3}]';
  XYZ = P_after * [XYZ; ones(1, size(XYZ, 2))];
  XYZ = bsxfun(@rdivide, XYZ(1:3, :), XYZ(4, :));
  for r = rows'
    key = [entries{r, 3}, '|', entries{r, 4}];
    try
      parfor_densePV(entries{r, 3}, entries{r, 4}, entries{r, 5}, RGB, XYZ, params);
      status(key) = 'ok';
    catch err
      if ~isempty(strfind(err.message, 'nonconformant'))
        status(key) = 'no_point';
      elseif ~isempty(strfind(err.message, 'quantile'))
        % Points are visible but no descriptor centre is: Octave's quantile refuses the empty
        % error list (MATLAB's gives NaN, so InLoc's score would be NaN).
        status(key) = 'no_frame';
      else
        rethrow(err);
      end
    end
  end
  fprintf('densepv: scan %s (%d / %d) done\n', scans{s}, s, numel(scans));
end

% Every candidate's score, read back from the reference's own per-candidate outputs.
fid = fopen(scores_csv, 'w');
fprintf(fid, 'query,db,status,score,mask_pixels,query_width,query_height\n');
for r = 1:size(entries, 1)
  q = entries{r, 3};
  db = entries{r, 4};
  key = [q, '|', db];
  if ~strcmp(status(key), 'ok')
    fprintf(fid, '%s,%s,%s,,,,\n', q, db, status(key));
    continue;
  end
  [~, dbbase, ~] = fileparts(db);
  synth = load(fullfile(params.output.synth.dir, q, [dbbase, params.output.synth.matformat]));
  if isempty(synth.RGB_flag)
    % A pose with a NaN: InLoc scores it 0 without rendering.
    fprintf(fid, '%s,%s,no_pose,%.17g,,,\n', q, db, double(synth.score));
    continue;
  end
  mask_pixels = sum(synth.RGB_flag(:));
  fprintf(fid, '%s,%s,ok,%.17g,%d,%d,%d\n', q, db, double(synth.score), mask_pixels, ...
          size(synth.Iq, 2), size(synth.Iq, 1));
  if ~isempty(dump_dir)
    % The exact images the reference scored: the shrunk photo, the render, its valid mask.
    [~, qbase, ~] = fileparts(q);
    imwrite(synth.Iq, fullfile(dump_dir, [qbase, '.query.png']));
    imwrite(synth.RGBpersp, fullfile(dump_dir, [qbase, '__', dbbase, '.render.png']));
    imwrite(uint8(synth.RGB_flag) * 255, fullfile(dump_dir, [qbase, '__', dbbase, '.mask.png']));
  end
end
fclose(fid);
