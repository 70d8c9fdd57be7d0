//! What the speed examples share: a SegFormer export's input configuration and the fixed photo
//! every run is timed on.

use rp_core::Grid;
use rp_predict::{ChannelOrder, ModelConfig, Resize};

/// A segmentation model at `width`×`height` configured as SegFormer exports are: RGB, 0..1 pixels
/// normalised with the ImageNet mean and standard deviation, the photo stretched to the input.
pub fn segformer_config(model: String, width: usize, height: usize) -> ModelConfig {
    ModelConfig {
        model,
        input_width: width,
        input_height: height,
        channel_order: ChannelOrder::Rgb,
        pixel_scale: 255.0,
        mean: [0.485, 0.456, 0.406],
        std: [0.229, 0.224, 0.225],
        resize: Resize::Stretch,
        allow_upscale: true,
    }
}

/// A fixed 504×378 RGB pattern (InLoc's working size).
pub fn test_photo() -> Grid<u8> {
    let mut photo = Grid::filled(504, 378, 3, 0u8);
    for (i, v) in photo.data.iter_mut().enumerate() {
        *v = ((i * 7 + i / 1512 * 13) % 256) as u8;
    }
    photo
}
