function B = inpaint_nans(A, varargin)
% Stand-in for the inpaint_nans that InLoc_demo's parfor_densePV calls on the render before
% image_normalization but does not ship. Its output at the NaN (hole) pixels cannot change the
% score: image_normalization takes the mean and the standard deviation over the render's mask
% only and sets every pixel outside the mask to 0. So the holes are filled with 0 here.
B = A;
B(isnan(B)) = 0;
end
